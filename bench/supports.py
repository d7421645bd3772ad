"""Does a trained map use its explorations? ``python bench/supports.py RUN DATA.h5 --splits S``

Scores a trained run (``vt train`` folder) on the fixed evaluation episodes of its fold (the
list ``vt score`` draws, at the run's k) and on fixed episodes of its training part, three ways:

* ``recorded``: the supports as recorded;
* ``inverted``: every support's label inverted (for the queried affordance and for every other
  affordance of its action), with its disk recoloured (green <-> red) and the touch vector left
  as recorded, so the explorations say the opposite of what happened;
* ``no supports``: every support's image replaced by the query's own image with no disk, its
  touch by the training mean (zero after standardisation), and its slot marked empty
  (``support_valid``), labels as recorded.

It prints the AUROC per affordance for each. A model whose AUROC does not move when the supports
say the opposite has learnt nothing from them: whatever it scores comes from the query image
alone (the ``centroid`` reference row's information, or a memory of the training
configurations). The paper's premise is that the explorations tell what the image cannot.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vtdata.fewshot.episodes import EpisodeDataset, EpisodeList, episode_loader, make_eval_episodes
from vtdata.fewshot.touch import TouchStats
from vtdata.splits import load_splits
from vtdata.store import load_dataset
from vtmodels.checkpoint import load_checkpoint
from vtmodels.evaluation.scoring import eval_episodes
from vtmodels.metrics import auroc
from vtmodels.prediction.predict import predict_scores

MODES = ("recorded", "inverted", "no supports")


class ProbedEpisodes(EpisodeDataset):
    """Episodes whose supports are altered as ``mode`` says (module docstring)."""

    mode = "recorded"

    def assemble(self, ids: Any) -> dict[str, np.ndarray]:
        batch = super().assemble(ids)
        if self.mode == "inverted":
            disk = self._disk[self._supports[np.asarray(ids, dtype=np.int64)]]  # (B, K, H, W)
            image = batch["support_image"]
            red, green = image[:, :, 0].copy(), image[:, :, 1].copy()
            image[:, :, 0] = np.where(disk, green, red)
            image[:, :, 1] = np.where(disk, red, green)
            batch["support_label"] = 1.0 - batch["support_label"]
            labels = batch["support_labels"]  # every affordance of the action: 1 <-> 0
            batch["support_labels"] = np.where(labels >= 0, 1.0 - labels, labels)
        elif self.mode == "no supports":
            k = batch["support_image"].shape[1]
            batch["support_image"] = np.repeat(batch["query_image"][:, None], k, axis=1)
            batch["support_mask"] = np.zeros_like(batch["support_mask"])
            batch["support_touch"] = np.zeros_like(batch["support_touch"])
            batch["support_valid"] = np.zeros_like(batch["support_valid"])
        return batch


def probe(
    model: Any, data: ProbedEpisodes, affordance: np.ndarray, precision: str
) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for mode in MODES:
        data.mode = mode
        scores, labels = predict_scores(
            model, episode_loader(data, 64, False, 0), precision=precision
        )
        out[mode] = {
            a: auroc(labels[affordance == a], scores[affordance == a])
            for a in sorted(set(affordance))
        }
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("data", type=Path)
    p.add_argument("--splits", type=Path, required=True)
    p.add_argument("--train-episodes", type=int, default=1000, help="of the training part")
    p.add_argument("--precision", default="bf16")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    ds = load_dataset(args.data)
    splits = load_splits(args.splits)
    model, meta = load_checkpoint(args.run)
    setting, fold, k = str(meta["setting"]), int(meta["fold"]), int(meta["k"])
    stats = TouchStats.from_dict(meta["touch_stats"])
    affordances = model.affordances or ds.affordances
    print(f"{args.run}: {meta['model']} ({meta['modality']}), {setting}, fold {fold}, k = {k}")
    for part in ("test", "train"):
        index = splits.sample_index(ds, setting, fold, part)
        if part == "test":
            episodes = eval_episodes(ds, splits, setting, fold, k)
        else:
            episodes = make_eval_episodes(ds, index, k=k, seed=1)
        kept = [e for e in episodes.episodes if e["affordance"] in affordances]
        if part == "train":
            kept = kept[: args.train_episodes]
        episodes = EpisodeList(episodes=kept, k=k, seed=episodes.seed)
        data = ProbedEpisodes(
            ds, index, k=k, modality=str(meta["modality"]), stats=stats, episodes=episodes
        )
        affordance = np.array([e["affordance"] for e in episodes.episodes])
        for mode, per in probe(model, data, affordance, args.precision).items():
            text = "  ".join(f"{a} {v:.3f}" for a, v in per.items())
            print(f"{part:5s} {mode:12s} {text}", flush=True)


if __name__ == "__main__":
    main()
