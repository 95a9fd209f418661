"""Writing a file so that a failure leaves nothing half-written: a temporary name, then a rename."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from workbench.errors import InputError

__all__ = ["replace_atomically", "replace_all_atomically", "check_outputs"]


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
    replace_all_atomically([(path, write)], option=option)
    return Path(path)


def replace_all_atomically(writes, *, option: str = "output") -> None:
    """:func:`replace_atomically` for several files ``[(path, write), ...]``: every file is written to
    its temporary name first, and only then are they all renamed, so a failure leaves none of them."""
    temporaries = []
    try:
        for path, write in writes:
            path = Path(path)
            folder = path.resolve().parent
            if not folder.is_dir():
                raise InputError(f"{option}: folder {str(folder)!r} does not exist")
            if path.is_dir():
                raise InputError(f"{option}: {str(path)!r} is a folder; give a file name")
            handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
            os.close(handle)
            temporaries.append(Path(temporary))
            write(temporaries[-1])
            os.chmod(temporary, 0o666 & ~_umask())
        for (path, _), temporary in zip(writes, temporaries):
            os.replace(temporary, path)
    finally:
        for temporary in temporaries:
            temporary.unlink(missing_ok=True)


def check_outputs(outputs: dict, inputs=()) -> None:
    """Check, before any work, every output (option -> path, or None when not asked for).

    Raises :class:`InputError` when an output's folder is missing, when it is a folder, when it is one
    of the ``inputs`` (paths or None: a command never writes over what it reads), or when two outputs
    name the same file.
    """
    read = {Path(p).resolve() for p in inputs if p is not None}
    written = {}
    for option, path in outputs.items():
        if path is None:
            continue
        resolved = Path(path).resolve()
        if not resolved.parent.is_dir():
            raise InputError(f"{option}: folder {str(resolved.parent)!r} does not exist")
        if resolved in read:
            raise InputError(f"{option}: {str(path)!r} is one of the input files; give a new file name")
        if resolved.is_dir():
            raise InputError(f"{option}: {str(path)!r} is a folder; give a file name")
        if resolved in written:
            raise InputError(f"{option} and {written[resolved]} name the same file; give two different files")
        written[resolved] = option
