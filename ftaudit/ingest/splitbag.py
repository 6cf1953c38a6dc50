"""rosbag2 bags split into several storage files, as ``ros2 bag record --max-bag-duration``
writes them: one storage file per split, written with rosbags' Writer one split at a time (so
that a long log is written in bounded memory), and one metadata.yaml that lists them all.

rosbags' Writer writes one storage file per bag; each split is written as a bag of its own in
a scratch folder inside the bag, its storage file moved into the bag as ``<bag>_<k>.<ext>``, and
the per-split metadata (counts, times) summed into the bag's metadata.yaml when it is closed.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from io import StringIO
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from ftaudit.ingest.write import Encoded, interleave

_INFO = "rosbag2_bagfile_information"


class SplitWriter:
    """A rosbag2 bag at ``path`` (a new folder) written split by split: ``write_split`` writes
    one storage file of serialized messages (every split has every topic, in the order of the
    first split's series), ``close`` the metadata.yaml. Use as a context manager."""

    def __init__(self, path: Path, plugin: StoragePlugin, store: Typestore) -> None:
        self.path, self.plugin, self.store = Path(path), plugin, store
        self.path.mkdir(parents=True)  # FileExistsError: never overwrites
        self.infos: list[dict[str, Any]] = []
        self.topics: list[tuple[str, str]] = []

    def __enter__(self) -> SplitWriter:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        if kind is None:
            self.close()

    def write_split(self, series: Sequence[Encoded]) -> Path:
        """Write the next split: the messages of ``series`` in log-time order; returns its
        storage file."""
        topics = [(s.topic, s.msgtype) for s in series]
        if not self.topics:
            self.topics = topics
        if topics != self.topics:
            raise ValueError(f"split {len(self.infos)} has topics {topics}, not {self.topics}")
        name = f"{self.path.name}_{len(self.infos)}"
        scratch = self.path / f".{name}"
        with Writer2(scratch, version=Writer2.VERSION_LATEST, storage_plugin=self.plugin) as w:
            conns = [w.add_connection(t, m, typestore=self.store) for t, m in topics]
            payloads = [iter(s.payloads) for s in series]
            write = w.write
            for k, t in interleave([s.log_ns for s in series]):
                write(conns[k], t, next(payloads[k]))
        info = YAML(typ="safe").load((scratch / "metadata.yaml").read_text())[_INFO]
        (stored,) = info["relative_file_paths"]
        target = self.path / f"{name}{Path(stored).suffix}"
        (scratch / stored).rename(target)
        shutil.rmtree(scratch)
        self.infos.append({**info, "relative_file_paths": [target.name]})
        self.infos[-1]["files"][0]["path"] = target.name
        return target

    def close(self) -> None:
        """Write metadata.yaml: the splits' files, counts and times summed."""
        files = [f for info in self.infos for f in info["files"] if f["message_count"]]
        starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files]
        ends = [s + f["duration"]["nanoseconds"] for s, f in zip(starts, files, strict=True)]
        start = min(starts, default=0)
        topics = []
        for k in range(len(self.topics)):
            counts = [info["topics_with_message_count"][k]["message_count"] for info in self.infos]
            topic = self.infos[0]["topics_with_message_count"][k]
            topics.append({**topic, "message_count": sum(counts)})
        info = {
            **(self.infos[0] if self.infos else {}),
            "relative_file_paths": [p for info in self.infos for p in info["relative_file_paths"]],
            "files": [f for info in self.infos for f in info["files"]],
            "message_count": sum(info["message_count"] for info in self.infos),
            "topics_with_message_count": topics,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": max(ends, default=start) - start},
        }
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        text = StringIO()
        yaml.dump({_INFO: info}, text)
        (self.path / "metadata.yaml").write_text(text.getvalue())


__all__ = ["SplitWriter"]
