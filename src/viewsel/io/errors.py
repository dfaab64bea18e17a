"""The one error type a user sees: a clear line that says what, where and how to fix it; and the line for an
error of the file system, naming the user's file (not the temporary one it was being written through)."""

import errno
import re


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


def user_path(path) -> str:
    """The file a user knows of a path viewsel was writing: a staging folder's file as the file it becomes
    (``RUN/.staging.x/ops/a.json`` -> ``RUN/ops/a.json``), a temporary file as its target (``.vp.csv.x.tmp`` ->
    ``vp.csv``)."""
    text = str(path)
    text = re.sub(r"/\.staging\.[^/]+", "", text)
    return re.sub(r"(^|/)\.([^/]+?)\.[^./]+\.tmp$", r"\1\2", text)


def os_error_line(e: OSError) -> str:
    """One line for an error of the file system: the path, what went wrong, the fix, and that nothing was
    changed (every stage stages its files and moves them in only when all are written)."""
    path = user_path(e.filename) if e.filename is not None else "a file"
    if isinstance(e, (FileExistsError, NotADirectoryError)):
        fix = "a run folder (--out) must be a folder, not a file or below one: choose another path"
    elif isinstance(e, IsADirectoryError):
        fix = "expected a file there, found a folder"
    elif isinstance(e, PermissionError) or e.errno == errno.EROFS:
        fix = "not writable: fix its permissions or write another run folder (--out)"
    elif e.errno == errno.ENOSPC:
        fix = "no space left on the device: free some and run again"
    else:
        fix = e.strerror or type(e).__name__
    return f"{path}: {e.strerror or type(e).__name__}; {fix}; nothing was changed"
