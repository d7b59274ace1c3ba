"""The one exception type for bad user input (files, fields, arguments).

The CLI prints these as a one-line message instead of a traceback. Messages name
the file or field and say what was expected.
"""


class InputError(ValueError):
    """Bad input: a malformed file, a missing key, a wrong shape, a NaN, ..."""
