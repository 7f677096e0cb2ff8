"""The exception hierarchy of tightpack.

Every error raised by the Rust core arrives as exactly one of these classes
(the mapping from the core's ``TpError`` variants lives in one place,
``python/src/errors.rs``). Each class also derives from the builtin a caller
would naturally catch, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "TightpackError",
    "ConfigError",
    "ScenarioError",
    "ActionError",
    "NotFoundError",
    "TightpackIOError",
    "InternalError",
]


class TightpackError(Exception):
    """Base class of every tightpack error."""


class ConfigError(TightpackError, ValueError):
    """A configuration value is malformed, unknown or out of range.

    The message names the dotted TOML field, what was given and what is allowed.
    """


class ScenarioError(TightpackError, ValueError):
    """A scenario that cannot be built or solved (object larger than a slot, ...)."""


class ActionError(TightpackError, ValueError):
    """An action that is not finite, has the wrong shape or dtype, or is out of range.

    The environment's state is left untouched: it keeps working afterwards.
    """


class NotFoundError(TightpackError, LookupError):
    """A handle, index, catalog entry or environment id that does not exist."""


class TightpackIOError(TightpackError, OSError):
    """Reading or writing a file failed."""


class InternalError(TightpackError, RuntimeError):
    """A bug inside tightpack: Rust code panicked under a call, and the panic was caught.

    The message names the call (for a batch: the env id, the env index and the
    env's call that panicked, ``step``, ``reset``, ...) and the panic's
    message. The envs that panicked need a reset; in a vector env the others
    completed the call normally. Please report it (the message and, from
    stderr, the panic's location).
    """
