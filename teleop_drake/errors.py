"""The one error type for problems the user can fix, and the runner that turns it into a usage
error for a module run as a script."""

import argparse


class UsageError(ValueError):
    """A problem the user can fix (a bad argument, a missing device, a busy port, a bad scenario);
    its message names the problem and the fix. The command line prints it as one line and exits
    with status 2; library callers catch it like any ValueError."""


def run_script(prog: str, description: str, add_arguments, run, argv=None) -> int:
    """`python -m <module>` for a command the CLI also offers: parses `argv` with the command's
    own arguments and runs it; a UsageError exits with status 2 and the usage, as argparse does."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except UsageError as e:
        parser.error(str(e))
