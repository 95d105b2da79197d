"""Exceptions that the CLI turns into one-line messages (exit code 2), and how they quote a value."""


def show(value) -> str:
    """A bad value as a one-line message quotes it: its repr, cut to 40 characters."""
    s = repr(value)
    return s if len(s) <= 40 else s[:37] + "..."


class MagbenchInputError(ValueError):
    """Bad user input: a scenario file, a recorded-data file or a CLI option.

    The message is one line and names the file and the key (or line) at fault.
    """


class ScenarioError(MagbenchInputError):
    """A scenario YAML file that does not validate."""


class DataFileError(MagbenchInputError):
    """A recorded-data file (CSV/JSON) that cannot be read."""
