"""The project's exception and warning types (one module, as scikit-learn keeps them)."""


class OpgraspError(ValueError):
    """A user mistake: bad input, bad flag, impossible request.

    The message says what is wrong and how to fix it; the CLI prints it as one line.
    """


class OpgraspWarning(UserWarning):
    """A soft failure the user should know about (e.g. no candidate found)."""
