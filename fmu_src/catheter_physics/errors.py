"""The errors of the physics: a bad value (ModelError), a step that cannot be solved
(SolverError), and a step whose result the model cannot represent (ValidityError, a
SolverError: the step fails the same way). Each carries a message that names what was
wrong."""


class ModelError(ValueError):
    """Bad parameter or input: names the variable and the offending value."""

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f"{name} = {value!r}: {reason}")


class SolverError(RuntimeError):
    """The step could not be solved even after splitting it; the state is unchanged."""


class ValidityError(SolverError):
    """The step's result is a state the model cannot represent (a penetration beyond
    contact.PENETRATION_MAX, a non-finite value): refused, the state is unchanged. The
    message names the cause and the variable to change (stepper.invalid_step)."""
