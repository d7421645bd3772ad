"""The fast WrenchStamped decoder against mcap-ros2-support's generic one for every frame_id
padding (the doubles start at the next 8-byte boundary after it), and its errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from vtdata.convert import ros2_messages as M


@pytest.mark.parametrize("frame_id", ["", "f", "ft", "ft_", "ft_f", "ft_fr", "ft_fra", "ft_fram"])
def test_wrench_decoder_matches_the_generic_one_for_every_padding(frame_id: str) -> None:
    schema = Schema(id=1, name=M.WRENCH_TYPE, encoding="ros2msg", data=M.WRENCH_MSGDEF.encode())
    generic = DecoderFactory().decoder_for("cdr", schema)
    fast = M.wrench_stamped_decoder(M.WRENCH_MSGDEF)
    assert generic is not None and fast is not None
    wrench = np.random.default_rng(len(frame_id)).normal(0, 3, 6)
    data = M.encode_wrench_stamped(1_700_000_000_123_456_789, frame_id, wrench)
    # 4-byte CDR header, stamp (8), frame_id length (4), its bytes and NUL, then 8-aligned
    start = 16 + len(frame_id) + 1
    start += (-(start - 4)) % 8
    assert len(data) == start + 48
    np.testing.assert_array_equal(M.wrench_values(fast(data)), wrench)
    np.testing.assert_array_equal(M.wrench_values(fast(data)), M.wrench_values(generic(data)))
    for cut in (3, 14, start - 1, len(data) - 1):
        with pytest.raises(ValueError, match=r"cut short|runs past"):
            fast(data[:cut])


def test_wrench_values_refuses_non_finite_values() -> None:
    fast = M.wrench_stamped_decoder(M.WRENCH_MSGDEF)
    assert fast is not None
    for bad in (math.nan, math.inf, -math.inf):
        data = M.encode_wrench_stamped(5, "ft", np.array([0.0, 1.0, bad, 0.0, 0.0, 0.0]))
        with pytest.raises(ValueError, match="non-finite"):
            M.wrench_values(fast(data))
