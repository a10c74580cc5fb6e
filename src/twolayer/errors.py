"""The one exception family that the CLI turns into a one-line message and exit code 2, and
:func:`read_npz`, which turns every way an ``.npz`` archive can be unreadable into it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["InputError", "read_npz"]


class InputError(ValueError):
    """Bad user input: a malformed file, an invalid option or an inconsistent model.

    The message names the file, line and column where they are known, so that the CLI can
    print it on one line without a traceback.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        line: int | None = None,
        column: int | None = None,
    ) -> None:
        self.message = message
        self.path = path
        self.line = line
        self.column = column
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = str(self.path)
            if self.line is not None:
                where += f":{self.line}"
                if self.column is not None:
                    where += f":{self.column}"
            where += ": "
        return where + self.message


_UNREADABLE = "not {what}: not a readable .npz archive (truncated, corrupt, or not one at all)"


def read_npz(path: str | Path, what: str, keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every array of the ``.npz`` archive ``path``, read into memory, pickles refused.

    Args:
        path: the archive.
        what: what the archive should be, for the messages (e.g. ``"a Q-table archive"``).
        keys: arrays it must hold.

    Raises:
        FileNotFoundError: there is no such file.
        InputError: the file is not a readable ``.npz`` archive (junk, truncated, corrupt,
            or holding pickled objects, which are never loaded) or lacks one of ``keys``;
            the message names the file.
    """
    import tokenize
    import zipfile
    import zlib

    import numpy as np

    p = Path(path)
    single = False
    try:
        loaded = np.load(p, allow_pickle=False)
        if isinstance(loaded, np.lib.npyio.NpzFile):
            with loaded as archive:
                arrays = {k: archive[k] for k in archive.files}
        else:
            single = True
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error):
        raise InputError(_UNREADABLE.format(what=what), path=str(p)) from None
    except (NotImplementedError, RuntimeError, SyntaxError, tokenize.TokenError):
        # zipfile: an unknown compression method, encryption; numpy: a garbled array header
        raise InputError(_UNREADABLE.format(what=what), path=str(p)) from None
    if single:
        raise InputError(f"not {what}: a single .npy array, not an .npz archive", path=str(p))
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise InputError(f"not {what}: it has no array {missing[0]!r}", path=str(p))
    return arrays
