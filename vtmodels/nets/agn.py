"""The attention-guided affordance network (AGN), paper section III-A, read top to bottom.

Inputs are one episode batch (layout fixed by :mod:`vtdata.fewshot.episodes`): a query image and the
queried affordance type, and ``K`` previous explorations (supports), each an image with its
manipulation location drawn as a green (success) or red (failure) disk, its exploration mask and
its touch vector. Output: an affordance map ``M``, the probability of success at every pixel.

Blocks, as the paper names them (shapes for the default config, ``B`` episodes, ``K`` supports)::

    CQB  query image (B,3,88,88) --dense CNN--> (B,64,44,44) --fc as 1x1 conv--> (B,64,44,44) ┐
         affordance one-hot (B,4) --MLP--> (B,64), tiled --> (B,64,44,44) ────────────────┴ concat,
         merge (1x1 conv) --> (B,64,44,44)
    PEB  support images (B·K,3,88,88) --CNN--> (B·K,64,11,11) --channel attention--> (B·K,64,11,11)
         --fc--> (B·K,64) ┐   (attention map (B·K,88,88) is trained against the exploration mask)
         touch (B·K,D) --MLP--> (B·K,64) ┴ concat, merge --> (B,K,64)
         mean over positive supports --> (B,64), over negative supports --> (B,64), each tiled
    USB  concat (B,192,44,44) --reduce--> (B,64,44,44) --1x1 conv /2--> (B,32,44,44)
         --1x1 conv--> (B,4,44,44) --bilinear--> (B,4,88,88), one map per affordance
         --the queried one's--> (B,1,88,88) --sigmoid--> M

With ``query_pathway="spatial"`` the query CNN is the paper's (B,64,11,11), the fusion runs on
11 x 11 and the USB is the paper's up-sampling stack::

    USB  concat (B,192,11,11) --reduce--> (B,64,11,11)
         --[ConvT x2, conv3x3 /2]--> (B,32,22,22) --[ConvT x2, conv3x3 /2]--> (B,16,44,44)
         --[ConvT x2, conv1x1]--> (B,4,88,88)

Loss (paper eq. 1, written as a quantity to minimise)::

    L = BCE(M(p_q), t) + lambda * mean_b[ sum_{i=1..K} (1/N) sum_{j=1..N} (y_ij - yhat_ij)^2 ]

``M(p_q)`` is the map at the query's manipulation point (nearest pixel), ``t`` the query's
success for the queried affordance, ``y_i`` the i-th support's exploration mask and ``yhat_i``
its attention map, ``N = 88 * 88`` pixels. The paper prints eq. 1 with a plus sign before the
log-likelihood; we minimise the usual BCE (its negation), which is what "binary cross-entropy
loss" means.

Choices where the paper is silent or ambiguous (each alternative that is cheap is a registry
entry in :mod:`vtmodels.registry`):

* **The query pathway is dense.** Read literally, the CQB's fc turns the query's 64 x 11 x 11
  map into one vector that is then "repeated 11 x 11 times", and the PEB's two vectors are tiled
  too: every cell of the USB's input is then the same vector, the USB is translation-equivariant,
  so away from the borders the map repeats with the ConvTranspose stride (8 px) and cannot put
  its maximum where the object is. The paper calls its network "akin to a semantic segmentation
  network" (FCN, Mask R-CNN), and those predict each pixel from spatial features; FCN (Long et
  al. 2015) reads a fully connected layer as a convolution. Two readings keep the query spatial
  (the support vectors stay tiled as the paper says; the fc is a 1x1 convolution, the same
  64 -> 64 weights at every cell, and the affordance vector is tiled and merged per cell):

  - ``query_pathway="spatial"``: the paper's CNN (64 x 11 x 11) and the USB. A pixel's map value
    can then depend on where it lies within its 8 px cell: one rule has 64 phases to be learnt
    in. Grasps learn this way; the pushes, whose outcome turns on which side of the push line
    (through a point of the outline) the mass lies, stay near chance at the CPU budget (registry
    entries ``agn-spatial``, ``agn-t-spatial``, ``baseline-spatial``).
  - ``query_pathway="dense"`` (default): as in DeepLab's dilated networks, the query CNN pools
    once (88 -> 44) and then widens its view with dilated convolutions instead of pooling
    (:class:`DenseCNN`, about 40 px to each side), the fusion runs on the 44 x 44 grid and a 1x1
    head's logits are bilinearly upsampled to 88 x 88 (:class:`DenseHead`). The map shifts with
    the image in 2 px steps. The support CNN stays the paper's.

  Measured on sim-vtgp (AGN-T, seen, fold 0, narrow recipe, fp32, one thread, ``bench/learn.py
  --models agn-t --set query_pathway=...``), test AUROC grasp / translate / cw / ccw after 400
  and 800 steps: spatial, seed 0, 0.803 / 0.651 / 0.547 / 0.476 and 0.831 / 0.625 / 0.546 /
  0.493; dense, seed 0, 0.845 / 0.655 / 0.793 / 0.725 and 0.902 / 0.799 / 0.861 / 0.857; dense,
  seed 1, 0.881 / 0.542 / 0.786 / 0.773 and 0.888 / 0.779 / 0.861 / 0.827 (the ``centroid``
  rule scores 0.706 / 0.860 / 0.864 / 0.897 on these episodes). A dense step
  costs about 1.4 times a spatial one. FCN-style skips from the query CNN's 22 x 22 and 44 x 44
  maps into the USB did not help the spatial pathway (0.772 / 0.638 / 0.459 / 0.487 and 0.799 /
  0.576 / 0.499 / 0.511 after 800 steps, seeds 0 and 1), and were not kept. The literal reading
  is ``query_pathway="tiled"`` (fc over the flattened map, then tiled; registry entries
  ``agn-tiled``, ``agn-t-tiled``, ``baseline-tiled``), so the difference is measured
  (``tests/test_localisation.py`` fits a synthetic localisation task with the default and not
  with the tiled reading).
* **Hidden CNN widths.** Only the CNN's output (64 x 11 x 11) is given. We use 16 and 32 channels
  for the first two 5x5 convolutions, doubling up to the stated 64, each followed by ReLU and 2x2
  max pooling (88 -> 44 -> 22 -> 11). The query and support CNNs have the same configuration and
  separate weights ("the configurations ... are the same"; sharing is not stated).
* **MLPs and merges.** "A hidden layer that converts the dimension to 64": ``Linear + ReLU``. Each
  "concatenated and merged" is ``Linear(2 * 64, 64) + ReLU`` (for the query, its per-cell form, a
  1x1 convolution); with ``modality="none"`` the support merge takes the 64-d vision vector
  alone.
* **Channel attention module and its attention map.** The paper calls it a channel attention
  module yet trains its "attention map" against a spatial region, so it must yield a spatial
  map. We use squeeze-and-excitation channel weights ``w = sigmoid(W2 relu(W1 avgpool(F)))``
  (reduction 4) giving ``G = F * w``, then a 1x1 convolution of ``G`` to one logit per cell,
  ``a = conv1x1(G)`` (11 x 11); the module's output is ``G * sigmoid(a)``, so the map the loss
  supervises is the one that gates what the fc layer sees. For the loss the 11 x 11 logits are
  bilinearly upsampled to 88 x 88 (``align_corners=False``) and passed through a sigmoid, so the
  MSE is over the paper's ``N`` pixels of the 88 x 88 exploration mask, unchanged.
* **Normalisation, and why the attention map needs it.** The paper names no normalisation layer;
  ``norm="none"`` is that reading, ``norm="batch"`` puts a BatchNorm2d after every convolution
  but the map's last 1x1 (:func:`vtmodels.nets.blocks.normalisation`), and the ``fast``
  training recipe (:data:`vtmodels.training.recipes.RECIPES`) sets it. Without it the attention
  map collapses within the
  first hundred steps to the all-zero map (test attention MSE at ``k * 81 / 7744``, 0.0508 for
  k = 5) and stays there: at initialisation the sigmoid is well above the masks' 1 % disk area
  everywhere, so the first MSE steps push every logit down together; once saturated the MSE's
  gradient ``2 (s - y) s (1 - s)`` is about ``2 s`` at a disk pixel and vanishes, and nothing
  else reopens the gate ``G * sigmoid(a)`` (the BCE gains little from noisy support features).
  The attention map's AUROC for the disk pixels on test episodes (``attention_auroc``, eval
  mode) shows it: 0.42 for the tiny AGN-T after 120 steps without normalisation (0.46 at Adam
  2e-3), 0.93 with batch norm (``tests/test_train.py``); for the full-size AGN on sim-ycbusr
  after 450 steps (``bench/learn.py``) 0.05 without normalisation (0.08 at Adam 2e-3) and 0.999
  with it, and 0.999 for AGN-T on sim-vtgp. A prior bias (``logit(0.01)``, as for
  rare classes in RetinaNet) only delays the collapse, a weight ``lambda = 10`` does not stop
  it; where the 11 x 11 logits are upsampled (before the sigmoid) is not the cause. With batch
  normalisation the paper's MSE trains the map, so it stays the loss.
* **Empty groups.** An episode may have no positive (or no negative) support. The group mean is
  ``sum_i l_i z_i / max(1, sum_i l_i)``: an empty group gives the zero vector, never 0/0.
* **192 -> 64 channels before the USB.** The paper says the three maps are "concatenated and
  bi-linear interpolated along concatenated dimension". Read literally, linear interpolation of
  192 channels to 64 (``align_corners=False``) samples channel position ``3c + 1`` exactly, i.e.
  keeps every third channel and discards two thirds of each branch's features without weights.
  Our default is a learned 1x1 convolution 192 -> 64 + ReLU, which keeps every channel and is
  the usual way to fuse concatenated maps; the literal interpolation is ``channel_reduction=
  "interpolate"`` (registry entry ``agn-t-interp``).
* **ConvTranspose kernel.** With stride 2 and padding 2, ``out = 2 * in - 6 + kernel +
  output_padding``, so exact doubling needs ``kernel + output_padding = 6``: kernel 6 with
  output_padding 0, or kernel 5 with output_padding 1 (output_padding must be below the stride).
  Kernel 6 is the default: divisible by the stride, every output pixel receives the same number
  of kernel taps (no checkerboard pattern); kernel 5 + output_padding 1 is ``upsample_kernel=5``
  (registry entry ``agn-t-k5``). Each ConvTranspose keeps its channels and is followed by ReLU.
* **lambda.** Not given in the paper; ``attention_weight = 1.0``.
* **The table around the object** (``table_weight``; 0, eq. 1 exactly, unless a recipe sets
  it). Eq. 1 supervises the map at the query's point only, and query points always lie on the
  object, so nothing tells the map what the table affords: after training it is as high there
  as anywhere (about 0.8 for a trained baseline on sim-vtgp, its maximum in an image corner), and
  the map's maximum, the place a planner would act, is off the object. With ``table_weight`` w
  the loss gains ``w * mean_j BCE(M_j, 0)`` over the query image's plain-table pixels ``j``:
  those farther than :data:`vtmodels.nets.map_loss.TABLE_MARGIN_PX` from the object, which is
  segmented from the table by colour as for the ``centroid`` reference
  (:func:`vtdata.segment.table_masks`; the margin keeps the pixels just outside a face, where a
  push's fingertip touches, out of the term). An empty table affords neither a grasp nor a
  push, so this adds true labels, not a prior.
* **One map per affordance** (``affordance_heads``). The paper gives the affordance type to the CQB
  as an input (one-hot, MLP to 64, merged with the query); read as the only place it enters, one map
  must serve every affordance, and the same pixel's labels for ``push_cw`` and ``push_ccw`` are
  nearly opposite, so the two affordances' episodes pull the same map in opposite directions unless
  the merge learns to gate whole channel sets by the one-hot. Our default keeps that input and makes
  the USB's last 1x1 convolution draw one map per affordance, reading the queried one, as Mask R-CNN
  (cited by the paper) predicts one mask per class and uses the class's own. The single map is
  ``affordance_heads=False`` (registry entry ``agn-t-onemap``; the tiled ablations keep it too,
  being the literal reading). Measured on sim-vtgp (seen, fold 0, vision only, trained on
  ``push_cw`` and ``push_ccw``, fast recipe, fp32, one thread, 600 steps; ``bench/learn.py --models
  agn --set modality=none --affordance push_cw --affordance push_ccw --train-auroc --set
  affordance_heads=...``): test AUROC cw / ccw 0.484 / 0.477 with one map (0.519 / 0.534 on training
  episodes), 0.833 / 0.836 with one map per affordance (0.783 / 0.797). The loss is unchanged: eq. 1
  reads the map of the queried affordance at the query's point.
* **Context before the USB** (``context``, default 0: none). With the spatial query pathway a
  map pixel sees the query image only within about 43 px (``tests/test_models.py``), while a push's
  outcome depends on where the whole object's centre of mass lies relative to the push line.
  ``context = n`` adds ``n`` residual dilated 3x3 convolutions (dilations 1, 2, 4) on the fused
  11 x 11 map (:class:`ContextBlock`; 67 px with two, the whole image with three). Measured on
  sim-vtgp (AGN-T, seen, fold 0, narrow recipe, fp32, one thread; grasp / translate / cw / ccw):
  after 1200 steps, no context 0.839 / 0.656 / 0.638 / 0.558; two, seed 0 0.854 / 0.715 / 0.851 /
  0.802 and seed 1 0.863 / 0.657 / 0.490 / 0.579; three 0.881 / 0.670 / 0.623 / 0.592. Two seeds
  of the same network differ more than the settings do, so the default stays without it.
* **Keypoints and lines** (``keypoints``, ``keypoint_lines``, ``keypoint_anchor``; default 0,
  none). A push's label at a pixel is the sign of the pixel's offset from a line through the
  centre of mass along the face's normal: a product of where the whole object lies and which
  face the pixel is on. ``keypoints = n`` gives the query map each cell's offsets from ``n``
  learned image points, ``keypoint_lines = m`` the dense head ``m`` signed distances to lines
  through them, and ``keypoint_anchor`` pulls the first point to the object's centre in
  training (:mod:`vtmodels.nets.keypoints`, where they are measured; ``agn-t-keypoints``).
* **Every decided map** (``label_all_maps``; off, eq. 1 exactly, unless a recipe sets it, as
  the CPU recipes do). Eq. 1 reads the queried map at the query's point, yet one push's outcome
  labels all three push maps there (a push that turned cw failed to translate and to turn ccw).
  With one map per affordance the BCE is then the mean over every map the outcome decides
  (:func:`vtmodels.nets.map_loss.decided_bce`; measured in :mod:`vtmodels.training.recipes`).
* **The explorations reach the map** (``support_pathway``; ``"registered"`` in the ``agn`` and
  ``agn-t`` entries, ``"peb"`` the paper's literal PEB alone, entries ``agn-peb`` and
  ``agn-t-peb``). The PEB's two group means, tiled, leave the map unmoved by its supports on
  our data: a support is another pose of the object, and what it says is about the hidden mass,
  not about the pixel it touched. The registered pathway (:mod:`vtmodels.nets.mass_belief`)
  keeps the
  PEB and adds: each support registered to the query by its object mask, its line carried into
  the query's frame, its outcome and touch turned into evidence over where the mass lies, a
  belief over the query's object cells and its mean ``m``, the head handed each pixel's moment
  arm about ``m`` (and about the centroid) along its face normal, and the ``centroid`` rule
  about ``m`` added to the push maps with a learned weight. With k = 0 the belief is uniform
  and ``m`` is the centroid. Trained with k drawn per episode from 0 to 5
  (:attr:`vtmodels.training.train_config.TrainConfig.k_min`), one model serves every k. Each support
  also predicts the others' outcomes from their moment arms about its own mass estimate
  (``consistency_weight``), a training signal taken from the explorations alone.
* **Initialisation.** Not given; He (Kaiming) uniform weights for ReLU and zero biases, drawn
  from an explicit ``torch.Generator`` (:func:`vtmodels.nets.blocks.init_parameters`).
* **The query's point** is the nearest pixel, ``(round(y), round(x))`` clamped into the image,
  the same rule :mod:`vtmodels.prediction.predict` uses to score an episode.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn

from vtdata.errors import VtError
from vtdata.fewshot.touch import MODALITIES, TOUCH_DIM
from vtdata.schema import AFFORDANCES, IMAGE_SIZE
from vtmodels.nets.blocks import (
    FEATURE_GRID,
    ChannelAttention,
    ContextBlock,
    ImageCNN,
    check_context,
    check_query_pathway,
    dense,
    dense_per_cell,
    group_means,
    init_parameters,
    normalisation,
    query_blocks,
    reduce_channels_by_interpolation,
    tile,
)
from vtmodels.nets.keypoints import KeypointLines, KeypointOffsets, check_keypoints, region_centre
from vtmodels.nets.map_loss import Batch, add_table_term, decided_bce, pixel_auroc, point_bce
from vtmodels.nets.mass_belief import GRASP_RULES, N_GEOMETRY, MassBelief

CHANNEL_REDUCTIONS = ("conv1x1", "interpolate")
SUPPORT_PATHWAYS = ("peb", "registered")
PUSH_HEADS = ("image", "geometry")
# push_head "geometry": the channels of vtmodels.nets.mass_belief.geometry_channels it reads
PUSH_INPUTS = {
    "all": tuple(range(N_GEOMETRY)),  # about the mass estimate and the centroid, near, object
    "mass": (0, 1, 2, 3, 4, 5, 12, 13),  # about the mass estimate only, near, object
    "arm": (0, 1, 12, 13),  # the moment arm about the mass estimate and its size, near, object
}
UPSAMPLE_KERNELS = (5, 6)  # kernel + output_padding = 6 doubles the size at stride 2, padding 2


@dataclass(frozen=True)
class AGNConfig:
    """Hyper-parameters of :class:`AGN` (paper section III-A where it is explicit)."""

    modality: str = "ft"  # touch input of the supports: none | ft | tactile | ft+tactile
    n_affordances: int = len(AFFORDANCES)  # length of the affordance one-hot
    query_pathway: str = "dense"  # query map: dense (44 x 44) | spatial (11 x 11) | tiled (literal)
    norm: str = "none"  # after each convolution: none (paper) | batch (BatchNorm2d)
    conv_channels: tuple[int, int] = (16, 32)  # first two 5x5 convs; the third has feature_dim
    feature_dim: int = 64  # the paper's 64: CNN output channels and every feature vector
    attention_reduction: int = 4  # squeeze-and-excitation bottleneck: feature_dim // reduction
    channel_reduction: str = "conv1x1"  # 192 -> 64 before the USB: conv1x1 | interpolate
    upsample_kernel: int = 6  # ConvTranspose kernel: 6 (output_padding 0) or 5 (output_padding 1)
    attention_weight: float = 1.0  # lambda in the loss
    table_weight: float = 0.0  # weight of the plain-table term of the loss; 0 is eq. 1 exactly
    affordance_heads: bool = True  # one output map per affordance, the queried one's is read
    context: int = 0  # residual dilated 3x3 convs on the fused map before the USB
    keypoints: int = (
        0  # learned keypoints whose offsets the query map gains (vtmodels.nets.keypoints)
    )
    keypoint_lines: int = 0  # signed distances to lines through them, into the dense head
    keypoint_anchor: float = 0.0  # weight of the term pulling keypoint 0 to the object's centre
    label_all_maps: bool = False  # with affordance_heads: the outcome labels every map it decides
    support_pathway: str = "peb"  # peb (the paper's group means, tiled) | registered (+ mass)
    consistency_weight: float = 1.0  # registered: weight of the supports' consistency BCE
    push_head: str = "image"  # registered: push maps from image + geometry | geometry alone
    push_inputs: str = "all"  # push_head geometry: the channels it reads (PUSH_INPUTS)
    grasp_rule: str = "distance"  # registered: the grasp map's rule term (mass_belief.GRASP_RULES)

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise VtError(f"modality {self.modality!r} is not one of {', '.join(MODALITIES)}")
        check_query_pathway(self.query_pathway)
        normalisation(self.norm, 1)
        if self.channel_reduction not in CHANNEL_REDUCTIONS:
            raise VtError(
                f"channel_reduction {self.channel_reduction!r} is not one of "
                f"{', '.join(CHANNEL_REDUCTIONS)}"
            )
        if self.upsample_kernel not in UPSAMPLE_KERNELS:
            raise VtError(
                f"upsample_kernel {self.upsample_kernel} cannot double 11 -> 22 at stride 2, "
                "padding 2: use 6 (output_padding 0) or 5 (output_padding 1)"
            )
        check_context(self.context)
        if self.push_head not in PUSH_HEADS:
            raise VtError(f"push_head {self.push_head!r} is not one of {', '.join(PUSH_HEADS)}")
        if self.grasp_rule not in GRASP_RULES:
            raise VtError(f"grasp_rule {self.grasp_rule!r} is not one of {', '.join(GRASP_RULES)}")
        if self.push_inputs not in PUSH_INPUTS:
            raise VtError(
                f"push_inputs {self.push_inputs!r} is not one of {', '.join(PUSH_INPUTS)}"
            )
        if self.support_pathway not in SUPPORT_PATHWAYS:
            raise VtError(
                f"support_pathway {self.support_pathway!r} is not one of "
                f"{', '.join(SUPPORT_PATHWAYS)}"
            )
        if self.support_pathway == "registered" and (
            self.query_pathway != "dense" or not self.affordance_heads
        ):
            raise VtError(
                "support_pathway 'registered' needs the dense query pathway and one map per"
                f" affordance (got query_pathway {self.query_pathway!r}, affordance_heads"
                f" {self.affordance_heads})"
            )
        check_keypoints(
            self.keypoints, self.keypoint_lines, self.query_pathway, self.keypoint_anchor
        )
        if self.feature_dim % self.attention_reduction or self.feature_dim % 4:
            raise VtError(
                f"feature_dim {self.feature_dim} must be divisible by 4 and by "
                f"attention_reduction {self.attention_reduction}"
            )

    @property
    def touch_dim(self) -> int:
        return TOUCH_DIM[self.modality]

    def tiny(self) -> AGNConfig:
        """The same network with a handful of channels, for fast tests."""
        return replace(self, conv_channels=(4, 8), feature_dim=16, attention_reduction=2)


# --------------------------------------------------------------------------------------------
# The network


class AGN(nn.Module):
    """Attention-guided affordance network (paper section III-A); see the module docstring."""

    def __init__(self, config: AGNConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        d = config.feature_dim
        cells = d * FEATURE_GRID * FEATURE_GRID
        # Current Query Block
        norm = config.norm
        maps = config.n_affordances if config.affordance_heads else 1
        lines = KeypointLines(d, config.keypoints, config.keypoint_lines)
        registered = config.support_pathway == "registered"
        cnn, fc, head = query_blocks(
            config.query_pathway, config.conv_channels, d, norm, config.upsample_kernel, maps,
            lines.lines + (N_GEOMETRY if registered else 0),
        )  # fmt: skip
        self.query_cnn, self.query_fc, self.lines = cnn, fc, lines
        self.affordance_mlp = dense(config.n_affordances, d)
        self.keypoints = KeypointOffsets(d, config.keypoints)
        self.query_merge = dense_per_cell(2 * d + 2 * config.keypoints, d, norm)
        # Previous Explorations Block
        self.support_cnn = ImageCNN(config.conv_channels, d, norm)
        self.attention = ChannelAttention(d, config.attention_reduction)
        self.support_fc = nn.Linear(cells, d)
        self.touch_mlp = dense(config.touch_dim, d) if config.touch_dim else None
        self.support_merge = dense(2 * d if self.touch_mlp else d, d)
        # Up-Sampling Block
        self.reduce = (
            dense_per_cell(3 * d, d, norm) if config.channel_reduction == "conv1x1" else None
        )
        self.context = ContextBlock(d, config.context, norm)
        self.usb = head
        # The registered support pathway (vtmodels.nets.mass_belief): supports -> mass -> geometry.
        self.mass = (
            MassBelief(d if self.touch_mlp else 0, d, config.grasp_rule) if registered else None
        )
        self.push_head = None
        if registered and config.push_head == "geometry":  # push maps from the geometry alone
            self.push_channels = PUSH_INPUTS[config.push_inputs]
            self.push_head = nn.Sequential(
                *dense_per_cell(len(self.push_channels), d, norm),
                nn.Conv2d(d, len(AFFORDANCES) - 1, 1),
            )
        init_parameters(self, generator or torch.Generator().manual_seed(0))
        if self.mass is not None:
            self.mass.reset_last()

    @property
    def affordances(self) -> tuple[str, ...] | None:
        """Affordances the model answers: ``None`` means any (the affordance is an input)."""
        return None

    def forward(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Returns ``map`` (B, 1, 88, 88) in [0, 1], its ``logit``, every affordance's map's
        ``logits`` (B, A, 88, 88; A = 1 without ``affordance_heads``), the ``keypoints`` (B, n,
        2) and ``attention`` (B, K, 88, 88) in [0, 1] (maps and attention in fp32); with
        ``keypoint_anchor`` and ``query_table`` also ``keypoint_centre`` (B, 2), the object's
        centre in the keypoints' coordinates."""
        support = batch["support_image"]  # (B, K, 3, 88, 88)
        b, k = support.shape[:2]

        # CQB: query image and affordance type -> a map (dense, spatial, or one vector tiled).
        query = self.query_fc(self.query_cnn(batch["query_image"]))  # (B, 64, g, g), g = 44 or 11
        grid = query.shape[-1]
        affordance = tile(self.affordance_mlp(batch["affordance"]), grid)  # (B, 64, g, g)
        offsets, points = self.keypoints.offsets_and_points(query)  # (B, 2n, g, g), (B, n, 2)
        query = self.query_merge(torch.cat([query, affordance, offsets], 1))  # (B, 64, g, g)

        # PEB: each support through CNN, attention, fc; fused with its touch vector.
        features = self.support_cnn(support.flatten(0, 1))  # (B·K, 64, 11, 11)
        features, attention_logits = self.attention(features)  # (B·K, 64, 11, 11), (B·K,1,11,11)
        vision = self.support_fc(features.flatten(1))  # (B·K, 64)
        touch = None
        if self.touch_mlp is not None:
            touch = self.touch_mlp(batch["support_touch"].flatten(0, 1))  # (B·K, 64)
            vision = torch.cat([vision, touch], 1)  # (B·K, 128)
        supports = self.support_merge(vision).reshape(b, k, self.config.feature_dim)  # (B, K, 64)
        valid = batch.get("support_valid")
        positive, negative = group_means(supports, batch["support_label"], valid)  # 2 x (B, 64)

        # USB: the query map and the two tiled support vectors -> 64 channels -> 1 x 88 x 88.
        fused = torch.cat([query, tile(positive, grid), tile(negative, grid)], 1)  # (B, 192, g, g)
        if self.reduce is not None:
            fused = self.reduce(fused)  # (B, 64, g, g)
        else:
            fused = reduce_channels_by_interpolation(fused, self.config.feature_dim)
        fused = self.lines(self.context(fused), offsets)  # (B, 64 + lines, g, g)
        mass = None
        if self.mass is not None:  # the supports read through the object's frame
            touch_k = None if touch is None else touch.reshape(b, k, touch.shape[-1])
            geometry, rule, mass, consistency = self.mass(batch, touch_k, grid)
            fused = torch.cat([fused, geometry.to(fused.dtype)], 1)  # (B, 64 + lines + 12, ...)
        maps = self.usb(fused).float()  # (B, 1 or A affordances, 88, 88)
        if mass is not None:  # the rule's term, at the map's resolution
            if self.push_head is not None:  # the pushes read no image feature
                inputs = geometry[:, list(self.push_channels)].to(fused.dtype)
                pushes = self.push_head(inputs).float()  # (B, 3, g, g)
                size = maps.shape[-2:]
                pushes = F.interpolate(pushes, size=size, mode="bilinear", align_corners=False)
                maps = torch.cat([maps[:, :1], pushes], 1)
            maps = maps + F.interpolate(
                rule, size=maps.shape[-2:], mode="bilinear", align_corners=False
            )
        logit = maps
        if self.config.affordance_heads:  # the queried affordance's map
            logit = (maps * batch["affordance"].float()[:, :, None, None]).sum(1, keepdim=True)

        attention = F.interpolate(
            attention_logits.float(),
            size=(IMAGE_SIZE, IMAGE_SIZE),
            mode="bilinear",
            align_corners=False,
        )  # (B·K, 1, 88, 88)
        out = {
            "map": torch.sigmoid(logit),
            "logit": logit,
            "logits": maps,
            "keypoints": points,
            "attention": torch.sigmoid(attention).reshape(b, k, IMAGE_SIZE, IMAGE_SIZE),
        }
        if mass is not None:
            out["mass"] = mass  # (B, 2) px
            if consistency is not None:
                out["support_consistency"] = consistency
        if self.config.keypoint_anchor and "query_table" in batch:  # the object's centre
            out["keypoint_centre"] = region_centre(batch["query_table"], grid)  # (B, 2)
        return out

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        """Paper eq. 1 (module docstring); returns the fp32 loss and its terms as floats."""
        return self.loss_from_outputs(self(batch), batch)

    def loss_from_outputs(
        self, out: dict[str, torch.Tensor], batch: Batch
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """The loss and its terms; in eval mode also ``attention_auroc``, the AUROC of the
        attention map's pixels for the exploration mask (:func:`pixel_auroc`, over the batch)."""
        if self.config.label_all_maps and self.config.affordance_heads and "query_labels" in batch:
            bce = decided_bce(out["logits"], batch)
        else:
            bce = point_bce(out["logit"], batch)
        mask = batch["support_mask"].float()  # (B, K, 88, 88)
        per_support = ((out["attention"] - mask) ** 2).mean(dim=(2, 3))  # (B, K)
        if "support_valid" in batch:  # slots an episode left empty carry no attention target
            per_support = per_support * batch["support_valid"].float()
        attention_mse = per_support.sum(1).mean()
        loss = bce + self.config.attention_weight * attention_mse
        metrics = {"bce": bce.item(), "attention_mse": attention_mse.item()}
        loss = add_table_term(loss, metrics, out["logit"], batch, self.config.table_weight)
        if "support_consistency" in out and self.config.consistency_weight:
            metrics["support_consistency"] = out["support_consistency"].item()
            loss = loss + self.config.consistency_weight * out["support_consistency"]
        if "keypoint_centre" in out:  # keypoint_anchor, in training (query_table is there)
            anchor = ((out["keypoints"][:, 0].float() - out["keypoint_centre"]) ** 2).sum(-1)
            anchor = anchor.mean()
            metrics["keypoint_anchor"] = anchor.item()
            loss = loss + self.config.keypoint_anchor * anchor
        metrics["loss"] = loss.item()
        if not self.training:  # evaluation: does the attention map find the exploration disk?
            metrics["attention_auroc"] = pixel_auroc(out["attention"], mask)
        return loss, metrics
