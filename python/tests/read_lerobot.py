"""Reads a LeRobot dataset with LeRobot's own dataset code (`ledataset.LeRobotDataset`, offline)
and prints, as JSON, what it holds: the number of frames and episodes, the fps, every frame's
episode, frame index, index, timestamp, episode_tick, task and vector features, and the
feature names: the Python side of tests/lerobot.rs.

Usage: target/python/bin/python python/tests/read_lerobot.py DATASET
"""

import json
import os
import sys
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
# datasets caches an Arrow copy of the data; keep it out of the user's home.
os.environ.setdefault("HF_DATASETS_CACHE", tempfile.mkdtemp(prefix="hf-datasets-"))

from ledataset.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

VECTORS = ("observation.state", "action", "observation.slave_torque_reference")


def main(root):
    ds = LeRobotDataset("bilateral/demonstrations", root=root)
    frames = []
    for i in range(len(ds)):
        item = ds[i]
        frames.append({
            "episode_index": int(item["episode_index"]),
            "frame_index": int(item["frame_index"]),
            "index": int(item["index"]),
            "timestamp": float(item["timestamp"]),
            "episode_tick": int(item["episode_tick"]),
            "task": item["task"],
            **{k: [float(v) for v in item[k]] for k in VECTORS},
        })
    print(json.dumps({
        "len": len(ds),
        "num_episodes": ds.num_episodes,
        "fps": ds.fps,
        "names": {k: ds.meta.features[k]["names"] for k in VECTORS},
        "stats_keys": sorted(ds.meta.stats) if ds.meta.stats is not None else None,
        "frames": frames,
    }))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: read_lerobot.py DATASET")
    main(sys.argv[1])
