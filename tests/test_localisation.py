"""A map that can localise: each default model fits a synthetic localisation task, the literal
tiled ablations cannot.

The task: a bright square at a random place in a dark, noisy query image; an episode's label is 1
when its query point lies inside the square, 0 elsewhere (half of each kind). Supports and touch
carry no information, and every episode asks for the same affordance (the default AGNs draw one
map per affordance: this task trains one of them). A map can only score this by looking at the
query image where the point is: with the query tiled (one vector over the whole 11 x 11 grid)
the map is the same 8-px pattern wherever the square is, so its AUROC stays near chance.

Tiny models with batch norm (the fast recipe's model fields), Adam, one thread, seeded; AUROC by
sklearn on a held-out batch.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from tests.test_models import one_torch_thread
from vtmodels.nets.map_loss import value_at_points
from vtmodels.registry import AffordanceModel
from vtmodels.training.train import resolve_model
from vtmodels.training.train_config import TrainConfig
from vtmodels.training.train_loop import train_one_epoch

pytestmark = pytest.mark.usefixtures(one_torch_thread.__name__)

SIDE_PX = 20  # the square's side
N_STEPS = 200
BATCH = 8
LR = 3e-3
K = 1  # supports per episode: uninformative, one keeps the steps cheap


def square_batch(rng: np.random.Generator, b: int, touch_dim: int) -> dict[str, torch.Tensor]:
    """``b`` episodes of the task in the Batch layout (module docstring)."""
    image = rng.uniform(0.0, 0.3, (b, 3, 88, 88)).astype(np.float32)
    corner = rng.integers(0, 88 - SIDE_PX + 1, (b, 2))  # (x, y) of the top-left pixel
    inside = np.arange(b) % 2 == 0
    points = np.empty((b, 2), np.float32)
    square = np.zeros((b, 88, 88), np.float32)
    for i, (x, y) in enumerate(corner):
        image[i, :, y : y + SIDE_PX, x : x + SIDE_PX] = 1.0
        square[i, y : y + SIDE_PX, x : x + SIDE_PX] = 1.0
        while True:  # a pixel inside (or outside) the square, uniformly
            p = rng.integers(0, 88, 2)
            if bool(((corner[i] <= p) & (p < corner[i] + SIDE_PX)).all()) == inside[i]:
                points[i] = p
                break
    return {
        "query_image": torch.from_numpy(image),
        "query_point": torch.from_numpy(points),
        "query_angle": torch.zeros(b),
        "affordance": torch.from_numpy(np.eye(4, dtype=np.float32)[np.zeros(b, np.int64)]),
        "label": torch.from_numpy(inside.astype(np.float32)),
        "support_image": torch.from_numpy(rng.uniform(0, 1, (b, K, 3, 88, 88)).astype(np.float32)),
        "support_mask": torch.zeros(b, K, 88, 88),
        "support_touch": torch.from_numpy(rng.normal(0, 1, (b, K, touch_dim)).astype(np.float32)),
        "support_label": torch.from_numpy(rng.integers(0, 2, (b, K)).astype(np.float32)),
        # the registered support pathway's inputs: the square is the object, the support an
        # uninformative grasp somewhere on a plain table
        "query_object": torch.from_numpy(square),
        "support_object": torch.zeros(b, K, 88, 88),
        "support_point": torch.from_numpy(rng.uniform(0, 87, (b, K, 2)).astype(np.float32)),
        "support_angle": torch.zeros(b, K),
        "support_labels": torch.tensor([[0.0, -1.0, -1.0, -1.0]]).repeat(b, K, 1),
    }


def batches(model: AffordanceModel, n: int, seed: int) -> Iterator[dict[str, torch.Tensor]]:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield square_batch(rng, BATCH, model.config.touch_dim)


def fitted_auroc(name: str) -> float:
    """Test AUROC of tiny ``name`` after :data:`N_STEPS` steps of the fast recipe's model fields
    (batch norm) and Adam at a constant :data:`LR`."""
    model = resolve_model(TrainConfig(model=name, recipe="fast", tiny=True, seed=0))[2]
    model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=LR)
    device = torch.device("cpu")
    train_one_epoch(model, batches(model, N_STEPS, 0), optimizer, device=device)
    test = square_batch(np.random.default_rng(1), 256, model.config.touch_dim)
    model.eval()
    with torch.no_grad():
        scores = value_at_points(model(test)["logit"], test["query_point"])
    return float(roc_auc_score(test["label"].numpy(), scores.numpy()))


def test_the_task_is_balanced_and_the_label_is_the_square() -> None:
    b = square_batch(np.random.default_rng(0), 64, 6)
    assert float(b["label"].mean()) == 0.5
    for img, (x, y), label in zip(b["query_image"], b["query_point"], b["label"], strict=True):
        assert (float(img[0, int(y), int(x)]) == 1.0) == bool(label)  # bright iff inside


@pytest.mark.parametrize("name", ["baseline", "agn", "agn-t"])
def test_default_models_localise_and_their_tiled_ablations_cannot(name: str) -> None:
    spatial, tiled = fitted_auroc(name), fitted_auroc(f"{name}-tiled")
    assert spatial >= 0.95, f"{name}: AUROC {spatial:.3f}"
    assert tiled <= 0.7, f"{name}-tiled: AUROC {tiled:.3f}"
