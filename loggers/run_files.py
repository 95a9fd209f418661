"""A simulated run as an MCAP file: the recording, its summary numbers and its full configuration."""
from __future__ import annotations

import json
from pathlib import Path

from loggers.mcap_writer import write_recording

__all__ = ["write_run", "RUN_CONFIG_ATTACHMENT", "SUMMARY_METADATA"]

RUN_CONFIG_ATTACHMENT = "run-config.json"
SUMMARY_METADATA = "summary"


def write_run(recording, summary: dict, path, *, command: list) -> Path:
    """Write ``recording`` to ``path`` with ``summary`` (as ``--summary-json`` prints it) as the
    metadata record ``summary`` and the run configuration (``command`` and every setting, plant and
    controller parameter) as the attachment ``run-config.json``."""
    configuration = {"command": list(command), **recording.metadata}
    return write_recording(recording, path, metadata_records={SUMMARY_METADATA: summary},
                           attachments=[(RUN_CONFIG_ATTACHMENT, "application/json",
                                         json.dumps(configuration, indent=2).encode())])
