"""`lidarcap`: one command, with a verb per job.

Each top-level verb has its own module here, with a `register(add_parser)` function
that adds the verb (and its sub-verbs) through the `add_parser` of the command's
subparsers; handlers import their heavy dependencies lazily so that `lidarcap --help`
stays fast.
"""

from __future__ import annotations

import argparse
import errno
import os
import sys

from common.errors import InputError
from lidarcap import __version__
from lidarcap.cli import body, data, evaluate, export, motions, run, simulate, study, train

# In the order they appear in `--help`: the flow from bodies and motions to results.
VERBS = (body, motions, simulate, data, train, evaluate, run, study, export)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lidarcap",
        description="Long-range LiDAR human motion capture: bodies, motions, "
                    "LiDAR simulation and LiDARCap training.")
    parser.add_argument("--version", action="version", version=f"lidarcap-synth {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    for verb in VERBS:
        verb.register(sub.add_parser)
    return parser


def describe_os_error(exc: OSError) -> str:
    """One line for a filesystem error: the path and the cause.

    With a path, the errno's standard text: h5py's messages run over several lines of
    library internals. Without one (h5py names the file only inside its message) the
    whole message, on one line.
    """
    where = exc.filename
    if exc.errno and where is not None:
        cause = os.strerror(exc.errno)
    else:
        cause = " ".join(str(exc).split())
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"no space left on {where if where is not None else 'the device'} ({cause})"
    if where is None:
        return cause
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    return f"{where}: {cause}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except InputError as exc:
        print(f"lidarcap: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:   # includes h5py's file errors
        print(f"lidarcap: error: {describe_os_error(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("lidarcap: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


