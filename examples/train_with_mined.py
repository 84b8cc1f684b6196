"""Mix mined corner cases into a base training set at a chosen ratio.

The base set is whatever you train on today (here: clips of normal driving,
a folder of videos or image-sequence folders); the mined set is a cornermine
export (``DEST/manifest.parquet``). One ``WeightedRandomSampler`` draws over
both, so that a fraction ``--oversample`` of every epoch comes from the mined
events and, within them, each event in proportion to its ``sample_weight``
(bounded by ``export --max-weight``)::

    p(base item i)  = (1 - r) / N_base
    p(mined item j) = r * w_j / sum(w)

Run::

    python examples/train_with_mined.py --base /data/normal_clips --mined /data/cm_top500 \\
        --oversample 0.2 --steps 50

It trains a tiny 3D-conv classifier (mined vs. base) for a few steps, which is
only there to show the loop; plug the loader into your own model. It prints
the fraction of mined items actually drawn, which should be close to the ratio.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import av
import cv2
import numpy as np
import torch
from torch import nn
from torch.utils.data import ConcatDataset, DataLoader, Dataset, WeightedRandomSampler

sys.path.insert(0, str(Path(__file__).resolve().parent))
from manifest_dataset import ManifestClipDataset  # noqa: E402

VIDEO_EXTS = (".mp4", ".mov", ".mkv", ".avi")


class BaseClipDataset(Dataset):
    """The first ``clip_len`` frames of every video in a folder, as (T, 3, H, W) float in [0, 1]."""

    def __init__(self, root: str | Path, clip_len: int = 8, size: tuple[int, int] = (128, 64)):
        self.paths = sorted(p for p in Path(root).rglob("*") if p.suffix.lower() in VIDEO_EXTS)
        if not self.paths:
            raise SystemExit(f"no videos below {root}")
        self.clip_len, self.size = clip_len, size

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict]:
        frames = []
        with av.open(str(self.paths[i])) as container:
            for f in container.decode(video=0):
                frames.append(cv2.resize(f.to_ndarray(format="rgb24"), self.size,
                                         interpolation=cv2.INTER_AREA))
                if len(frames) == self.clip_len:
                    break
        while len(frames) < self.clip_len:  # short video: repeat the last frame
            frames.append(frames[-1])
        video = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float().div_(255.0)
        return video, {"mined": torch.tensor(0.0)}


class MinedClips(Dataset):
    """The export's events with the same item layout as the base set (target mined = 1)."""

    def __init__(self, dest: str | Path, clip_len: int, size: tuple[int, int]):
        self.events = ManifestClipDataset(dest, clip_len=clip_len, size=size)

    def __len__(self) -> int:
        return len(self.events)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict]:
        video, _ = self.events[i]
        return video, {"mined": torch.tensor(1.0)}


def mixed_sampler(n_base: int, mined_weights: np.ndarray, ratio: float,
                  num_samples: int) -> WeightedRandomSampler:
    """Per-item probabilities over [base..., mined...]: a share ``ratio`` for the mined items,
    split by their weights, and 1 - ratio spread evenly over the base items."""
    if not 0.0 <= ratio <= 1.0:
        raise SystemExit(f"--oversample must lie in [0, 1], got {ratio}")
    w = np.asarray(mined_weights, dtype=np.float64)
    probs = np.concatenate([np.full(n_base, (1.0 - ratio) / n_base), ratio * w / w.sum()])
    return WeightedRandomSampler(torch.from_numpy(probs), num_samples, replacement=True)


def main(argv: list[str] | None = None) -> float:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", required=True, help="folder of normal-driving videos")
    ap.add_argument("--mined", required=True, help="a cornermine export folder (DEST)")
    ap.add_argument("--oversample", type=float, default=0.2, help="share of mined items per epoch")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--clip-len", type=int, default=4)
    args = ap.parse_args(argv)
    size = (128, 64)
    base = BaseClipDataset(args.base, args.clip_len, size)
    mined = MinedClips(args.mined, args.clip_len, size)
    data = ConcatDataset([base, mined])  # base items first, then the mined ones
    weights = mined.events.rows["sample_weight"].to_numpy(dtype=np.float64)
    sampler = mixed_sampler(len(base), weights, args.oversample, args.steps * args.batch)
    loader = DataLoader(data, batch_size=args.batch, sampler=sampler)
    torch.manual_seed(0)
    model = nn.Sequential(nn.Conv3d(3, 8, 3, padding=1), nn.ReLU(), nn.AdaptiveAvgPool3d(1),
                          nn.Flatten(), nn.Linear(8, 1))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    drawn = mined_drawn = 0
    for step, (video, target) in enumerate(loader):
        logits = model(video.transpose(1, 2)).squeeze(1)  # (N, T, C, H, W) -> (N, C, T, H, W)
        loss = nn.functional.binary_cross_entropy_with_logits(logits, target["mined"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        drawn += len(video)
        mined_drawn += int(target["mined"].sum())
        if step % 10 == 0:
            print(f"step {step}: loss {loss.item():.4f}")
    share = mined_drawn / drawn
    print(f"{len(base)} base + {len(mined)} mined items; drew {drawn}, of which "
          f"{mined_drawn} mined ({share:.0%}, asked for {args.oversample:.0%})")
    return share


if __name__ == "__main__":
    main()
