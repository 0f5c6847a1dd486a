"""Stage 4: the solvers that advance a State over a communication step (model.SOLVERS)."""
