"""Writing a file so that a failure leaves nothing half-written: a temporary name, then a rename."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from workbench.errors import InputError

__all__ = ["replace_atomically", "refuse_overwriting"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def replace_atomically(path, write, *, option: str = "output") -> Path:
    """Call ``write(temporary_path)``, then rename the temporary file to ``path``.

    The temporary file is in ``path``'s folder (so the rename is atomic) and gets the permissions a
    new file would; on any failure it is removed. A missing folder raises :class:`InputError` naming
    ``option``.
    """
    path = Path(path)
    folder = path.resolve().parent
    if not folder.is_dir():
        raise InputError(f"{option}: folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise InputError(f"{option}: {str(path)!r} is a folder; give a file name")
    handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
    os.close(handle)
    try:
        write(Path(temporary))
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def refuse_overwriting(outputs: dict, inputs) -> None:
    """Raise :class:`InputError` when an output (option -> path or None) is one of the ``inputs``
    (paths or None) or a folder: a command never writes over what it reads."""
    read = {Path(p).resolve() for p in inputs if p is not None}
    for option, path in outputs.items():
        if path is None:
            continue
        if Path(path).resolve() in read:
            raise InputError(f"{option}: {str(path)!r} is one of the input files; give a new file name")
        if Path(path).is_dir():
            raise InputError(f"{option}: {str(path)!r} is a folder; give a file name")
