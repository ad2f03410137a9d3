"""Command line: ``torch-hyper <command> ...`` (also ``python -m torch_hyper``).

One module per command (``table1``, ``profile``), each with ``add_parser(subparsers)`` and
``run(args) -> exit status``; the shared option types and the usage error are in
:mod:`._options`, the program (parser, error and Ctrl-C handling) in :mod:`._app`. A command
only parses and prints: the work is in library modules (:mod:`torch_hyper.table1`,
:mod:`torch_hyper.profile`). To add a command, write such a module and add its ``add_parser``
to ``_app._COMMANDS`` (or register it with :func:`command` before :func:`main` runs).

Errors in user input print one line ``torch-hyper <cmd>: error: ...`` to stderr and exit with
status 2, without a traceback; Ctrl-C prints one line and exits with status 130.
"""

from ..table1 import table1_values as table1_values
from ._app import build_parser as build_parser
from ._app import command as command
from ._app import main as main
from ._options import UsageError as UsageError
from ._options import int_arg as int_arg
from ._options import parse_number as parse_number

__all__ = [
    "UsageError",
    "build_parser",
    "command",
    "int_arg",
    "main",
    "parse_number",
    "table1_values",
]
