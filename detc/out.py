"""The output folder of a command: made, or refused with one line, before any work runs."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def writable_dir(out) -> Path:
    """``out`` as a Path to a folder that exists and can be written (made if missing).

    Raises:
        controllers.errors.BadOutput: the folder cannot be made (a file stands in its way, no
            permission) or cannot be written.
    """
    from controllers.errors import BadOutput

    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise BadOutput(f"cannot make the output folder {str(out)!r}: a file stands where a "
                        "folder is needed") from None
    except OSError as exc:
        raise BadOutput(f"cannot make the output folder {str(out)!r}: {exc.strerror}") from None
    try:
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise BadOutput(f"cannot write into the output folder {str(out)!r}: "
                        f"{exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise BadOutput(f"cannot write into the output folder {str(out)!r}: permission denied")
    return path
