"""The one error type a user sees: a clear line that says what, where and how to fix it."""


class ViewselError(Exception):
    """Bad input or a stage that cannot succeed.

    The CLI prints ``str(error)`` as one line and exits with code 2; the
    traceback is shown only with ``--verbose``. The message names the file,
    the key or object, and what would fix it.
    """

    exit_code = 2

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP (what ``timeout``, CI cancellation and a closed terminal send), raised where the
    program is, as Ctrl-C raises KeyboardInterrupt: every staging folder and temporary file is removed on the
    way out, so only whole files remain. The CLI exits with 128 + ``signum``."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)
