"""How the command-line tools report a user's mistake: one line on standard error, exit
status 2, no traceback. A bug still ends in a traceback (it is not in USER_ERRORS)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path


class UserError(Exception):
    """A mistake in what the user typed or pointed at, said in one line."""


class ServerUnavailable(UserError):
    """No rollout server answers at the address given."""


#: What a tool reports as the user's mistake rather than as a bug.
USER_ERRORS: tuple[type[BaseException], ...] = (
    UserError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
)


def run(main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """`main(argv)`, with a user's mistake printed as ``<tool>: error: <message>`` and exit
    status 2 (argparse's own status for bad arguments)."""
    from py_client.config import ConfigError
    from py_client.server_process import die_with_parent_from_env

    die_with_parent_from_env()  # a tool started by the study's runner ends with it
    try:
        return main(argv)
    except (*USER_ERRORS, ConfigError) as e:
        print(f"{Path(sys.argv[0]).name}: error: {e}", file=sys.stderr)
        return 2
