"""The one user-error type: the CLI prints its message on one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user (protocol, id, path, data file).

    The message must name the file and, where there is one, the line and the field, e.g.
    ``protocols/exp2.yaml:14: conditions[2].force_N: must be > 0``.
    """


def where(path: object, line: int | None = None, field: str | None = None) -> str:
    """Format the ``file[:line][: field]`` prefix that every UserError message starts with."""
    out = str(path)
    if line is not None:
        out += f":{line}"
    if field:
        out += f": {field}"
    return out
