"""The two errors of the physics: a bad value (ModelError) and a step that cannot be
solved (SolverError). Both carry a message that names what was wrong."""


class ModelError(ValueError):
    """Bad parameter or input: names the variable and the offending value."""

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f"{name} = {value!r}: {reason}")


class SolverError(RuntimeError):
    """The step could not be solved even after splitting it; the state is unchanged."""
