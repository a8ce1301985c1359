"""Errors that the command line reports as a one-line message and a non-zero exit code."""


class ScemosError(Exception):
    """A problem with the user's input (a file, an argument, a dataset); not a bug."""


class DataError(ScemosError):
    """A dataset, mesh, checkpoint or cache file is missing or malformed. Name the file in the message."""
