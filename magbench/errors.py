"""Exceptions that the CLI turns into one-line messages (exit code 2)."""


class MagbenchInputError(ValueError):
    """Bad user input: a scenario file, a recorded-data file or a CLI option.

    The message is one line and names the file and the key (or line) at fault.
    """


class ScenarioError(MagbenchInputError):
    """A scenario YAML file that does not validate."""


class DataFileError(MagbenchInputError):
    """A recorded-data file (CSV/JSON) that cannot be read."""
