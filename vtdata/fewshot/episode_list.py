"""The fixed evaluation episodes of a fold as a file: :class:`EpisodeList` (DESIGN section 6).

Every model and reference row of a (setting, fold, k) is scored on the same list, saved as JSON
with its sha256 beside the results; :func:`vtdata.fewshot.episodes.make_eval_episodes` draws it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vtdata import schema as S
from vtdata.atomic import write_text_atomic
from vtdata.errors import VtError
from vtdata.splits import canonical_json

EPISODES_FORMAT = 1


@dataclass(frozen=True)
class EpisodeList:
    """A fixed list of episodes: ``{"query": int, "supports": [int] * k, "affordance": str}``.

    Sample indices refer to the dataset (``/samples`` rows). ``meta`` records what the list was
    made for (dataset and split sha256, setting, fold). ``sha256`` is the hex sha256 of the
    canonical JSON (sorted keys, no spaces) of :meth:`to_dict` without the ``sha256`` key.
    """

    episodes: list[dict[str, Any]]
    k: int
    seed: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.episodes)

    def to_dict(self) -> dict[str, Any]:
        return {
            "vt_episodes": EPISODES_FORMAT,
            "k": self.k,
            "seed": self.seed,
            "meta": self.meta,
            "episodes": self.episodes,
        }

    @property
    def sha256(self) -> str:
        return hashlib.sha256(canonical_json(self.to_dict())).hexdigest()

    def to_json(self) -> str:
        """The file's text: canonical JSON with its ``sha256``, one line, newline-terminated."""
        d = self.to_dict()
        d["sha256"] = self.sha256
        return canonical_json(d).decode("utf-8") + "\n"

    @classmethod
    def from_json(cls, text: str, source: str = "episode list") -> EpisodeList:
        """Parse and verify (format, fields, sha256); errors name ``source`` and the field."""
        try:
            d = json.loads(text)
        except ValueError as e:
            raise VtError(f"{source}: not valid JSON ({e})") from None
        if not isinstance(d, dict) or d.get("vt_episodes") != EPISODES_FORMAT:
            raise VtError(f"{source}: field vt_episodes is missing or not {EPISODES_FORMAT}")
        for key, kind in (("k", int), ("seed", int), ("meta", dict), ("episodes", list)):
            if not isinstance(d.get(key), kind):
                raise VtError(f"{source}: field {key} is missing or not a {kind.__name__}")
        k = d["k"]
        for i, ep in enumerate(d["episodes"]):
            ok = (
                isinstance(ep, dict)
                and set(ep) == {"query", "supports", "affordance"}
                and isinstance(ep["query"], int)
                and isinstance(ep["supports"], list)
                and len(ep["supports"]) == k
                and all(isinstance(s, int) for s in ep["supports"])
                and ep["affordance"] in S.AFFORDANCES
            )
            if not ok:
                raise VtError(
                    f"{source}: field episodes[{i}] is {ep!r}, expected"
                    f" {{'query': int, 'supports': [int] * {k}, 'affordance': one of"
                    f" {', '.join(S.AFFORDANCES)}}}"
                )
        out = cls(episodes=d["episodes"], k=k, seed=d["seed"], meta=d["meta"])
        if "sha256" in d and d["sha256"] != out.sha256:
            raise VtError(
                f"{source}: field sha256 is {d['sha256']}, but the content hashes to {out.sha256}:"
                " the file was edited or corrupted; make it again"
            )
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_json` to ``path`` atomically (temporary file + rename)."""
        return write_text_atomic(Path(path), self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EpisodeList:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise VtError(f"{path}: cannot read the episode list ({e})") from None
        return cls.from_json(text, source=str(path))
