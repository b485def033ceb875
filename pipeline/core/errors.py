"""The errors a user can cause, as distinct from bugs.

`python -m pipeline` prints a `UserError` as one `error: ...` line and exits with status 2;
any other exception is a bug and keeps its traceback. Raise these wherever input from the
user (a flag, a config value, a path, an artifact on disk) is refused, naming what is wrong.
"""

from __future__ import annotations


class UserError(ValueError):
    """Something the user asked for cannot be done; the message names the field or path."""


class ConfigError(UserError, TypeError):
    """A config field that is unknown, of the wrong type or out of range. A TypeError as well
    as a ValueError, so callers that caught either before keep working."""
