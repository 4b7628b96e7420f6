"""Filters a LeRobot dataset in Python as a user would with pandas: keeps the episodes whose
index is not listed, renumbers episodes and frames, and writes the same layout to OUT (data,
episodes, tasks, info; stats copied): the edited dataset tests/lerobot.rs trains on.

Usage: target/python/bin/python python/tests/filter_lerobot.py DATASET OUT EPISODE [EPISODE ...]
"""

import json
import shutil
import sys
from pathlib import Path

import pandas as pd


def main(src, out, drop):
    src, out = Path(src), Path(out)
    data = pd.read_parquet(src / "data/chunk-000/file-000.parquet")
    episodes = pd.read_parquet(src / "meta/episodes/chunk-000/file-000.parquet")
    keep = [e for e in episodes["episode_index"] if e not in drop]
    renumber = {old: new for new, old in enumerate(keep)}
    data = data[data["episode_index"].isin(keep)].copy()
    data["episode_index"] = data["episode_index"].map(renumber)
    data["index"] = range(len(data))
    episodes = episodes[episodes["episode_index"].isin(keep)].copy()
    episodes["episode_index"] = episodes["episode_index"].map(renumber)
    lengths = episodes["length"].tolist()
    starts = [sum(lengths[:i]) for i in range(len(lengths))]
    episodes["dataset_from_index"] = starts
    episodes["dataset_to_index"] = [s + n for s, n in zip(starts, lengths)]
    (out / "data/chunk-000").mkdir(parents=True)
    (out / "meta/episodes/chunk-000").mkdir(parents=True)
    data.to_parquet(out / "data/chunk-000/file-000.parquet", index=False)
    episodes.to_parquet(out / "meta/episodes/chunk-000/file-000.parquet", index=False)
    shutil.copy(src / "meta/tasks.parquet", out / "meta/tasks.parquet")
    shutil.copy(src / "meta/stats.json", out / "meta/stats.json")
    info = json.loads((src / "meta/info.json").read_text())
    info.update(total_episodes=len(keep), total_frames=len(data), splits={"train": f"0:{len(keep)}"})
    (out / "meta/info.json").write_text(json.dumps(info, indent=4))
    print(json.dumps({"episodes": len(keep), "frames": len(data)}))


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit("usage: filter_lerobot.py DATASET OUT EPISODE [EPISODE ...]")
    main(sys.argv[1], sys.argv[2], {int(e) for e in sys.argv[3:]})
