"""The registered affordance models' names, default touch inputs and one-line descriptions.

Plain data without torch, so that ``vt train --help`` can list the models without importing
them; :mod:`vtmodels.registry` holds the classes and configs under the same names (a test keeps
the two equal).
"""

from __future__ import annotations

# name -> the default --modality of the model (its config's ``modality``)
MODALITIES: dict[str, str] = {
    "baseline": "ft",
    "agn": "ft",
    "agn-t": "ft+tactile",
    "agn-peb": "ft",
    "agn-t-peb": "ft+tactile",
    "agn-tactile": "tactile",
    "agn-vision": "none",
    "agn-t-k5": "ft+tactile",
    "agn-t-interp": "ft+tactile",
    "agn-t-onemap": "ft+tactile",
    "agn-t-keypoints": "ft+tactile",
    "baseline-spatial": "ft",
    "agn-spatial": "ft",
    "agn-t-spatial": "ft+tactile",
    "baseline-tiled": "ft",
    "agn-tiled": "ft",
    "agn-t-tiled": "ft+tactile",
}

DESCRIPTIONS: dict[str, str] = {
    "baseline": "Veres et al. 2020 (reconstruction): vision + F/T, one affordance, no attention;"
    " dense query map",
    "agn": "AGN, paper III-A: vision + F/T, affordance type input, attention loss; dense query"
    " map; supports registered to the query by their masks and read as a mass belief"
    " (vtmodels.nets.mass_belief)",
    "agn-t": "AGN-T, paper III-A: vision + F/T + 48-d tactile; dense query map; registered"
    " supports read as a mass belief (vtmodels.nets.mass_belief)",
    "agn-peb": "AGN with the paper's literal support pathway only: support vectors averaged by"
    " outcome and tiled (ablation)",
    "agn-t-peb": "AGN-T with the paper's literal support pathway only: support vectors averaged"
    " by outcome and tiled (ablation)",
    "agn-tactile": "AGN with vision + 48-d tactile only (ablation)",
    "agn-vision": "AGN with vision only, no touch input (ablation)",
    "agn-t-k5": "AGN-T-spatial with ConvTranspose kernel 5 + output_padding 1 instead of kernel 6",
    "agn-t-interp": "AGN-T with the paper's literal 192 -> 64 linear interpolation along channels",
    "agn-t-onemap": "AGN-T with one map for every affordance (ablation of the per-affordance maps)",
    "agn-t-keypoints": "AGN-T whose dense head also reads each pixel's signed distances to lines"
    " through 4 learned keypoints, the first pulled to the object's centre in training"
    " (vtmodels.nets.keypoints)",
    "baseline-spatial": "baseline with the 11x11 query map and the up-sampling block (ablation)",
    "agn-spatial": "AGN with the 11x11 query map and the up-sampling block (ablation)",
    "agn-t-spatial": "AGN-T with the 11x11 query map and the up-sampling block (ablation)",
    "baseline-tiled": "baseline with the literal query pathway: one query vector tiled (ablation)",
    "agn-tiled": "AGN with the literal query pathway: one query vector tiled over 11x11 (ablation)",
    "agn-t-tiled": "AGN-T with the literal query pathway: one query vector tiled (ablation)",
}

__all__ = ["DESCRIPTIONS", "MODALITIES"]
