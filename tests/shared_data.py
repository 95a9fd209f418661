"""Where the tests find the shared, read-only data sets (never copied into the repository).

``WORKBENCH_DATASETS`` names the folder if set; otherwise ``../shared/datasets`` beside the clone,
then ``/work/shared/datasets``.
"""
import os
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]


def datasets_folder() -> Path:
    """The first folder of the candidates that exists (the last candidate if none does)."""
    candidates = [Path(os.environ["WORKBENCH_DATASETS"])] if "WORKBENCH_DATASETS" in os.environ else []
    candidates += [REPOSITORY.parent / "shared" / "datasets", Path("/work/shared/datasets")]
    return next((folder for folder in candidates if folder.is_dir()), candidates[-1])


EMPS = datasets_folder() / "emps"
