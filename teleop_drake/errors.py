"""The one error type for problems the user can fix."""


class UsageError(ValueError):
    """A problem the user can fix (a bad argument, a missing device, a busy port, a bad scenario);
    its message names the problem and the fix. The command line prints it as one line and exits
    with status 2; library callers catch it like any ValueError."""
