"""A LeRobot v3.0 dataset on disk, written with pyarrow and PyAV (no lerobot needed).

The layout follows LeRobot's ``codebase_version`` ``v3.0`` (the format of
lerobot 0.4 to 0.6; ``v2.1`` is refused by lerobot >= 0.4.4):

- ``meta/info.json``: the version, ``fps``, the totals, the path templates
  ``data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet`` and
  ``videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4``, and
  ``features`` (dtype, shape, names; a video's ``info``);
- ``data/chunk-000/file-000.parquet``: one row per frame, every feature that is
  not a video plus ``timestamp`` (seconds since the episode's start),
  ``frame_index`` (within the episode), ``episode_index``, ``index`` (in the
  dataset) and ``task_index``;
- ``videos/<key>/chunk-000/file-000.mp4``: every episode's frames one after the
  other (:mod:`~mirror_imitation.apps.export.video`);
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode: its tasks,
  length, range of rows (``dataset_from_index``, ``dataset_to_index``), its files,
  and its start and end time in each mp4;
- ``meta/tasks.parquet``: the task texts as a pandas index named ``task`` with
  a ``task_index`` column (lerobot reads a task as ``tasks.iloc[i].name``);
- ``meta/stats.json``: min, max, mean, std, count and the 1/10/50/90/99 %
  quantiles of every feature (a video's per colour channel, in [0, 1]).

Small datasets fit one file of each kind, so every chunk and file index is 0.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.export.video import VideoWriter, video_info

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
INDEX_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass(frozen=True)
class Feature:
    """One feature of every frame: ``dtype`` (``float32``, ``int64``, ``bool`` or ``video``), ``shape``, ``names``."""

    key: str
    dtype: str
    shape: tuple[int, ...]
    names: Sequence[str] | None = None

    def info(self) -> dict[str, Any]:
        """Its entry in ``features`` of ``meta/info.json``."""
        return {
            "dtype": self.dtype,
            "shape": list(self.shape),
            "names": None if self.names is None else list(self.names),
        }


@dataclass
class Episode:
    """One episode: its ``task`` text, each non-video feature's values per frame, each video's frames (H, W, 3)."""

    task: str
    columns: dict[str, np.ndarray]
    videos: dict[str, Iterable[np.ndarray]] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """The number of frames."""
        return len(next(iter(self.columns.values())))


def _arrow_type(feature: Feature) -> Any:
    import pyarrow as pa

    scalar = {"float32": pa.float32(), "int64": pa.int64(), "bool": pa.bool_()}[feature.dtype]
    return scalar if feature.shape == (1,) else pa.list_(scalar, feature.shape[0])


def _column(feature: Feature, values: np.ndarray) -> Any:
    """One data column: a scalar per frame, or a fixed-size list of ``shape[0]`` values."""
    import pyarrow as pa

    kind = {"float32": np.float32, "int64": np.int64, "bool": np.bool_}[feature.dtype]
    flat = pa.array(np.ascontiguousarray(values, dtype=kind).reshape(-1))
    return flat if feature.shape == (1,) else pa.FixedSizeListArray.from_arrays(flat, feature.shape[0])


def _stats(values: np.ndarray) -> dict[str, list[Any]]:
    """LeRobot's statistics of a feature over frames (N, d)."""
    x = values.astype(np.float64).reshape(len(values), -1)
    out: dict[str, list[Any]] = {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [len(x)],
    }
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


class _PixelStats:
    """The statistics of a video's pixels per colour channel, in [0, 1], from exact 256-level histograms."""

    def __init__(self) -> None:
        self.hist = np.zeros((3, 256), dtype=np.int64)
        self.frames = 0

    def add(self, image: np.ndarray) -> None:
        for c in range(3):
            self.hist[c] += np.bincount(image[..., c].ravel(), minlength=256)
        self.frames += 1

    def stats(self) -> dict[str, list[Any]]:
        levels = np.arange(256) / 255.0
        total = self.hist.sum(axis=1)
        mean = (self.hist * levels).sum(axis=1) / total
        std = np.sqrt((self.hist * (levels[None, :] - mean[:, None]) ** 2).sum(axis=1) / total)
        cum = np.cumsum(self.hist, axis=1) / total[:, None]

        def per_channel(values: np.ndarray) -> list[Any]:
            return [[[float(v)]] for v in values]  # (3, 1, 1), as LeRobot keeps image statistics

        out = {
            "min": per_channel(levels[np.argmax(self.hist > 0, axis=1)]),
            "max": per_channel(levels[255 - np.argmax(self.hist[:, ::-1] > 0, axis=1)]),
            "mean": per_channel(mean),
            "std": per_channel(std),
            "count": [self.frames],
        }
        for q in QUANTILES:
            out[f"q{int(round(q * 100)):02d}"] = per_channel(levels[np.argmax(cum >= q, axis=1)])
        return out


def _tasks_table(tasks: Sequence[str]) -> Any:
    """``meta/tasks.parquet`` as pandas writes a frame indexed by ``task`` (so pandas reads the index back)."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": None}
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("task", pa.string())], metadata={"pandas": json.dumps(pandas_meta)}
    )
    return pa.table({"task_index": list(range(len(tasks))), "task": list(tasks)}, schema=schema)


def write_dataset(
    root: Path, *, fps: int, features: Sequence[Feature], episodes: Sequence[Episode], robot_type: str
) -> dict[str, Any]:
    """Write a LeRobot v3.0 dataset of ``episodes`` into the empty folder ``root``; its ``meta/info.json`` content.

    Every episode holds a value per frame of each non-video feature and the frames of each video feature.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not episodes or any(ep.length < 1 for ep in episodes):
        raise ValueError("a dataset needs at least one episode, and every episode at least one frame")
    data_features = [f for f in features if f.dtype != "video"]
    video_features = [f for f in features if f.dtype == "video"]
    tasks = list(dict.fromkeys(ep.task for ep in episodes))
    columns: dict[str, list[np.ndarray]] = {f.key: [] for f in data_features}
    index_values: dict[str, list[np.ndarray]] = {name: [] for name in INDEX_COLUMNS}
    rows: list[dict[str, Any]] = []
    pixels = {f.key: _PixelStats() for f in video_features}
    writers: dict[str, VideoWriter] = {}
    start = 0
    seconds = dict.fromkeys(pixels, 0.0)
    try:
        for e, ep in enumerate(episodes):
            n = ep.length
            for f in data_features:
                columns[f.key].append(np.asarray(ep.columns[f.key]).reshape(n, *(() if f.shape == (1,) else f.shape)))
            index_values["timestamp"].append((np.arange(n) / fps).astype(np.float32))
            index_values["frame_index"].append(np.arange(n, dtype=np.int64))
            index_values["episode_index"].append(np.full(n, e, dtype=np.int64))
            index_values["index"].append(np.arange(start, start + n, dtype=np.int64))
            index_values["task_index"].append(np.full(n, tasks.index(ep.task), dtype=np.int64))
            row: dict[str, Any] = {"episode_index": e, "tasks": [ep.task], "length": n}
            row |= {
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": start,
                "dataset_to_index": start + n,
            }
            for f in video_features:
                if f.key not in writers:
                    path = root / VIDEO_PATH.format(video_key=f.key, chunk_index=0, file_index=0)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    writers[f.key] = VideoWriter(path, fps, f.shape[:2])
                count = 0
                for image in ep.videos[f.key]:
                    writers[f.key].add(image)
                    pixels[f.key].add(image)
                    count += 1
                if count != n:
                    raise ValueError(f"episode {e} has {n} rows but {count} frames of {f.key}")
                row |= {f"videos/{f.key}/chunk_index": 0, f"videos/{f.key}/file_index": 0}
                row |= {
                    f"videos/{f.key}/from_timestamp": seconds[f.key],
                    f"videos/{f.key}/to_timestamp": seconds[f.key] + n / fps,
                }
                seconds[f.key] += n / fps
            row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            rows.append(row)
            start += n
    finally:
        for writer in writers.values():
            writer.close()
    arrays = {f.key: np.concatenate(columns[f.key]) for f in data_features}
    index = {name: np.concatenate(values) for name, values in index_values.items()}
    fields = [(f.key, _arrow_type(f)) for f in data_features]
    fields += [(name, pa.float32() if name == "timestamp" else pa.int64()) for name in INDEX_COLUMNS]
    data = [_column(f, arrays[f.key]) for f in data_features] + [pa.array(index[name]) for name in INDEX_COLUMNS]
    table = pa.Table.from_arrays(data, schema=pa.schema(fields))
    data_path = root / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, data_path, compression="snappy")
    (root / EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), root / EPISODES_PATH)
    pq.write_table(_tasks_table(tasks), root / "meta" / "tasks.parquet")
    stats = {k: _stats(v) for k, v in {**arrays, **index}.items()}
    stats |= {k: p.stats() for k, p in pixels.items()}
    fileio.write_json(root / "meta" / "stats.json", stats)
    info = _info(fps, features, robot_type, episodes=len(episodes), frames=start, tasks=len(tasks))
    fileio.write_json(root / "meta" / "info.json", info)
    return info


def _info(
    fps: int, features: Sequence[Feature], robot_type: str, *, episodes: int, frames: int, tasks: int
) -> dict[str, Any]:
    described: dict[str, Any] = {}
    for f in features:
        described[f.key] = f.info()
        if f.dtype == "video":
            described[f.key]["info"] = video_info(fps, f.shape[:2])
    described["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for name in INDEX_COLUMNS[1:]:
        described[name] = {"dtype": "int64", "shape": [1], "names": None}
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if any(f.dtype == "video" for f in features) else None,
        "features": described,
    }
