"""The simulator's output is bit-identical to the version before its stages became named functions.

Running experiment sweeps (and every published synthetic figure) depend on the exact scenes, so
any change to the simulator's arithmetic or to the order of its random draws must fail here. The
digests were recorded from the single-function simulator (commit 5e549d3) and cover every array
of :class:`~causaltraj.data.synthetic.SyntheticScenes` (the BEV raster and ``truth`` included).

NumPy picks its float32 kernels (sin, cos, exp, …) by the CPU's SIMD extensions at run time, and the
AVX-512 and AVX2 kernels round some results differently by an ulp: the same code gives other bits on
a CPU without AVX-512 (measured: with ``NPY_DISABLE_CPU_FEATURES="AVX2 FMA3"`` the digests change
again). So the digests are recorded per SIMD target: on an AVX-512 machine (Intel Xeon, commit
5e549d3) and on an AVX2-only one (AMD EPYC without AVX-512, 2026-12-23, at unchanged simulator code).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from causaltraj.data.synthetic import Intervention, SyntheticConfig, SyntheticScenes, generate_scenes


def scenes_digest(scenes: SyntheticScenes) -> str:
    """SHA-256 over the dtype, shape and bytes of every array of ``scenes``, in a fixed order."""
    h = hashlib.sha256()
    arrays = {
        name: getattr(scenes, name)
        for name in (
            "target_history",
            "future",
            "neighbour_history",
            "neighbour_valid",
            "neighbour_type",
            "map_polylines",
            "map_points_mask",
            "map_offsets",
            "origin",
            "heading",
            "lateral_maneuver",
            "longitudinal_maneuver",
            "domain",
            "bev",
        )
    }
    arrays |= {f"truth.{k}": v for k, v in sorted(scenes.truth.items())}
    for name, value in arrays.items():
        h.update(name.encode())
        if value is None:
            h.update(b"None")
            continue
        value = np.ascontiguousarray(value)
        h.update(f"{value.dtype.str}{value.shape}".encode())
        h.update(value.tobytes())
    return h.hexdigest()


#: (id, generate_scenes keyword arguments)
CASES = {
    "source_seed0": dict(num_scenes=300, domain="source", seed=0),
    "shifted_seed3_chunks": dict(num_scenes=257, domain="shifted", seed=3, chunk_size=64),
    "zone_train_occluded": dict(
        num_scenes=200, domain="zone_train", seed=1, config=SyntheticConfig(pedestrian_occlusion=0.5)
    ),
    "zone_test_do_spurious": dict(num_scenes=150, domain="zone_test", seed=2, intervention=Intervention(spurious=True)),
    "brake_train_bev": dict(
        num_scenes=120,
        domain="brake_train",
        seed=4,
        config=SyntheticConfig(with_bev=True, history_steps=8, future_steps=10, dt=0.4),
    ),
    "brake_test_resample": dict(
        num_scenes=100,
        domain="brake_test",
        seed=5,
        intervention=Intervention(resample_spurious=True, crossing_pedestrian=False),
    ),
    "source_do_pedestrian": dict(
        num_scenes=100,
        domain="source",
        seed=7,
        intervention=Intervention(crossing_pedestrian=True, pedestrian_visible=True),
    ),
}

#: digests on a CPU whose NumPy dispatches to AVX-512 (``AVX512_SKX``)
DIGESTS_AVX512 = {
    "brake_test_resample": "f86f3db1e9519fd89ef74d28f80d49a64114e2de0725b63ecc53a4e0cda1b683",
    "brake_train_bev": "be8d8ac7a5a276c7a1c3a771adc74bdb97d341c1454d9cb24fbf044fbe968703",
    "shifted_seed3_chunks": "d04dec22eb7697364028b98f28a8ed6595d56233158e67b2876702ddfff074fe",
    "source_do_pedestrian": "b8dd96b2d81fb57c41d65ed6341c4d439e804afc88c0a1bae02fbd0558077af5",
    "source_seed0": "5569e56f44a4bc5de91561d50031c9724fe33fe6ad739bc55e41bb2396b3a6ac",
    "zone_test_do_spurious": "d816a46cd6040a8974da4c1bd20dd56ec870679d3fbea947230decd799e43e9d",
    "zone_train_occluded": "69b595686d6381cabe3c061c0cde6785d958f4d3c14e5abf5da38c959d16f260",
}


#: digests on an AVX2 + FMA3 CPU without AVX-512: the cases whose float32 kernels round differently
DIGESTS_AVX2 = {
    **DIGESTS_AVX512,
    "brake_test_resample": "b058d374330d93fc4fd09a4e4c9d4b7f4550172d7dcd486523ed56071084463b",
    "source_do_pedestrian": "0640a0ea8511ec3881a44a83d45badf7e604bffee861957ae543fd259383a1b6",
    "source_seed0": "e7d2c10790adc1dcd9b5d92cecace06fe65a0b60cf72b66e319535ca439b937b",
}


def recorded_digests() -> dict[str, str]:
    """The digests of this CPU's SIMD target (NumPy's run-time dispatch); skips where none is recorded."""
    try:  # NumPy 2 moved it
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:
        from numpy.core._multiarray_umath import __cpu_features__ as features

    if features.get("AVX512_SKX"):
        return DIGESTS_AVX512
    if features.get("AVX2") and features.get("FMA3"):
        return DIGESTS_AVX2
    found = sorted(k for k, v in features.items() if v)
    pytest.skip(f"no simulator digests recorded for a CPU with NumPy SIMD features {found} (recorded: AVX-512, AVX2)")


@pytest.mark.parametrize("case", sorted(CASES))
def test_generate_scenes_is_bit_identical(case):
    assert scenes_digest(generate_scenes(**CASES[case])) == recorded_digests()[case]


def test_the_digest_sees_a_one_ulp_change():
    scenes = generate_scenes(num_scenes=20, seed=0)
    before = scenes_digest(scenes)
    scenes.future[3, 4, 1] = np.nextafter(scenes.future[3, 4, 1], np.float32(np.inf))
    assert scenes_digest(scenes) != before
