"""Dataset reading (format: training/DATASET.md), keyframe hints, and a SYNTHETIC stand-in.

The synthetic dataset (``make_synthetic``) is smooth random curves with the right shapes and
dtypes; it exists only to test the pipeline end to end and carries no motion meaning.
"""

from __future__ import annotations

import argparse
import os
import zipfile
from dataclasses import dataclass

import numpy as np

from .model import N_ACTIONS, N_FRAMES, N_JOINTS, POSE_DIM

PELVIS = 0


class DatasetError(ValueError):
    """A dataset file that does not follow DATASET.md; the message names the file."""


@dataclass
class Dataset:
    """Arrays of one dataset file (see DATASET.md)."""

    poses: np.ndarray  # [N, 160, 69] f32
    joints: np.ndarray  # [N, 160, 22, 3] f32
    action: np.ndarray  # [N] int32
    subject: np.ndarray  # [N] int32
    split: np.ndarray  # [N] int8
    mean: np.ndarray  # [69] f32
    std: np.ndarray  # [69] f32
    path: str = "<memory>"

    def indices(self, split: int) -> np.ndarray:
        """Clip indices of one split (0 train, 1 val, 2 test)."""
        return np.nonzero(self.split == split)[0]

    def normalise(self, poses: np.ndarray) -> np.ndarray:
        """(poses - mean) / std."""
        return (poses - self.mean) / self.std


_SPEC = {
    "poses": (np.float32, lambda n: (n, N_FRAMES, POSE_DIM)),
    "joints": (np.float32, lambda n: (n, N_FRAMES, N_JOINTS, 3)),
    "action": (np.int32, lambda n: (n,)),
    "subject": (np.int32, lambda n: (n,)),
    "split": (np.int8, lambda n: (n,)),
    "mean": (np.float32, lambda n: (POSE_DIM,)),
    "std": (np.float32, lambda n: (POSE_DIM,)),
}


def load_dataset(path: str) -> Dataset:
    """Read and validate a dataset .npz; raises DatasetError naming the file on any problem."""
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DatasetError(f"{path}: cannot read as .npz: {e}") from e
    with z:
        missing = [k for k in _SPEC if k not in z.files]
        if missing:
            raise DatasetError(f"{path}: missing arrays {missing} (have {sorted(z.files)})")
        try:
            arrs = {k: z[k] for k in _SPEC}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:  # truncated member
            raise DatasetError(f"{path}: corrupt array data: {e}") from e
    n = arrs["poses"].shape[0] if arrs["poses"].ndim >= 1 else -1
    for k, (dt, shp) in _SPEC.items():
        a = arrs[k]
        if a.dtype != dt:
            raise DatasetError(f"{path}: array '{k}' has dtype {a.dtype}, expected {np.dtype(dt)}")
        if a.shape != shp(n):
            raise DatasetError(f"{path}: array '{k}' has shape {a.shape}, expected {shp(n)}")
    if n == 0:
        raise DatasetError(f"{path}: no clips")
    for k in ("poses", "joints", "mean", "std"):
        if not np.all(np.isfinite(arrs[k])):
            raise DatasetError(f"{path}: array '{k}' has non-finite values")
    if np.any(arrs["std"] <= 0):
        raise DatasetError(f"{path}: 'std' must be > 0 (floor it when writing)")
    if np.any((arrs["action"] < 0) | (arrs["action"] >= N_ACTIONS)):
        raise DatasetError(f"{path}: 'action' values outside 0..{N_ACTIONS - 1}")
    if np.any((arrs["split"] < 0) | (arrs["split"] > 2)):
        raise DatasetError(f"{path}: 'split' values outside 0..2")
    if len(np.nonzero(arrs["split"] == 0)[0]) == 0:
        raise DatasetError(f"{path}: no training clips (split == 0)")
    return Dataset(path=path, **arrs)


def save_dataset(path: str, ds: Dataset) -> None:
    """Write a dataset in the DATASET.md format."""
    np.savez(
        path,
        poses=ds.poses.astype(np.float32),
        joints=ds.joints.astype(np.float32),
        action=ds.action.astype(np.int32),
        subject=ds.subject.astype(np.int32),
        split=ds.split.astype(np.int8),
        mean=ds.mean.astype(np.float32),
        std=ds.std.astype(np.float32),
    )


def make_synthetic(n: int = 64, seed: int = 0) -> Dataset:
    """SYNTHETIC smooth random clips (sums of low-frequency sinusoids); no motion meaning.

    Joints are a fixed random linear map of the poses plus a drifting pelvis so hints and
    poses are correlated (the ControlNet has something to learn). Action shifts the mean.
    """
    rng = np.random.default_rng(seed)
    tt = np.linspace(0.0, 1.0, N_FRAMES)[None, :, None]
    action = rng.integers(0, N_ACTIONS, n).astype(np.int32)
    poses = np.zeros((n, N_FRAMES, POSE_DIM))
    for _ in range(3):
        f = rng.uniform(0.5, 3.0, (n, 1, POSE_DIM))
        ph = rng.uniform(0, 2 * np.pi, (n, 1, POSE_DIM))
        a = rng.uniform(0.05, 0.4, (n, 1, POSE_DIM))
        poses += a * np.sin(2 * np.pi * f * tt + ph)
    poses += 0.3 * action[:, None, None]
    poses[:, :, 66:] = np.cumsum(poses[:, :, 66:] * 0.01, axis=1)  # root translation drifts
    lin = rng.normal(0, 0.05, (POSE_DIM, N_JOINTS * 3))
    joints = (poses @ lin).reshape(n, N_FRAMES, N_JOINTS, 3)
    joints[:, :, :, :] += poses[:, :, None, 66:69]
    subject = rng.integers(0, 8, n).astype(np.int32)
    split = np.where(subject < 6, 0, np.where(subject == 6, 1, 2)).astype(np.int8)
    poses = poses.astype(np.float32)
    mean = poses[split == 0].reshape(-1, POSE_DIM).mean(0)
    std = np.maximum(poses[split == 0].reshape(-1, POSE_DIM).std(0), 1e-2)
    return Dataset(
        poses=poses,
        joints=joints.astype(np.float32),
        action=action,
        subject=subject,
        split=split,
        mean=mean.astype(np.float32),
        std=std.astype(np.float32),
        path="<synthetic>",
    )


def keyframe_hints(rng: np.random.Generator, joints: np.ndarray, max_keys: int = 5,
                   p_history: float = 0.5, max_history: int = 10, p_empty: float = 0.1):
    """Keyframe joint hints from clips' own joints, as in DIP/OmniControl training.

    joints [B, F, 22, 3] -> (hint [B, F, 22, 3] f32, mask [B, F, 22] f32). Per clip: with
    probability p_empty nothing is given (the branch must then leave the base alone);
    otherwise 1..max_keys random frames each give one random joint; with probability
    p_history the pelvis of the first 1..max_history frames is also given (the runtime's
    history hint). Entries not given are zero in both tensors.
    """
    b, f, j, _ = joints.shape
    mask = np.zeros((b, f, j), np.float32)
    for i in range(b):
        if rng.random() < p_empty:
            continue
        k = int(rng.integers(1, max_keys + 1))
        frames = rng.choice(f, size=k, replace=False)
        mask[i, frames, rng.integers(0, j, k)] = 1.0
        if rng.random() < p_history:
            mask[i, : int(rng.integers(1, max_history + 1)), PELVIS] = 1.0
    hint = (joints * mask[..., None]).astype(np.float32)
    return hint, mask


class Batcher:
    """Random training batches (normalised poses, actions, joints) from one split."""

    def __init__(self, ds: Dataset, split: int, batch: int, seed: int):
        self.ds = ds
        self.idx = ds.indices(split)
        if len(self.idx) == 0:
            raise DatasetError(f"{ds.path}: split {split} is empty")
        self.batch = batch
        self.rng = np.random.default_rng(seed)
        self.xn = ds.normalise(ds.poses).astype(np.float32)

    def state(self) -> dict:
        """RNG state, for resumable training."""
        return self.rng.bit_generator.state

    def set_state(self, st: dict) -> None:
        """Restore the RNG state saved by ``state``."""
        self.rng.bit_generator.state = st

    def next(self, with_hints: bool):
        """One batch dict: x0, action, hint, mask (hints zero unless with_hints)."""
        sel = self.rng.choice(self.idx, size=self.batch, replace=len(self.idx) < self.batch)
        out = {"x0": self.xn[sel], "action": self.ds.action[sel]}
        if with_hints:
            out["hint"], out["mask"] = keyframe_hints(self.rng, self.ds.joints[sel])
        else:
            out["hint"] = np.zeros((self.batch, N_FRAMES, N_JOINTS, 3), np.float32)
            out["mask"] = np.zeros((self.batch, N_FRAMES, N_JOINTS), np.float32)
        return out


def main(argv=None) -> None:
    """CLI: write a SYNTHETIC dataset file for pipeline tests."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", required=True)
    ap.add_argument("--clips", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    save_dataset(a.out, make_synthetic(a.clips, a.seed))
    print(f"wrote SYNTHETIC dataset {a.out} ({a.clips} clips)")


if __name__ == "__main__":
    main()
