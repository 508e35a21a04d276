"""The derived tables of the comparisons (Fig. 9c, Fig. 19b, Fig. 20) hold beyond the embedded
demonstrations: on a longer pause, a partial last chord and another shape they come out as on the
embedded one (``EXPECTED_*``, measured there; ``tests/test_experiments.py`` runs the scripts end
to end on the embedded demonstrations and checks these tables there).

Each case calls the experiment's own ``compare`` in this process (Fig. 18-19 with the figure's
arms and seeds, Fig. 20 with one arm and two seeds, Fig. 9 with 1,000 min-time intervals).
"""

import os
import sys

import numpy as np
import pytest

from gdmp_jax.demos import make_demo
from gdmp_jax.sampling import spatial_sampling

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments"))

import fig09_min_time_comparison as fig09  # noqa: E402
import fig18_insertion as fig18  # noqa: E402
import fig20_welding as fig20  # noqa: E402

#: Fig. 9c on the embedded insertion demonstration (Delta = 6 mm, 0.3 m/s, 1 m/s^2), as
#: (reproduction, constraints, optimal).
#: ALDMP fails all three: its DMP in lambda starts and ends at rest where the demonstration in
#: lambda moves at unit speed, so it cuts the first bend (15.8 mm off) and stops 10.8 mm short.
EXPECTED_FIG09 = {"gdmp": (True, True, True), "dmp": (False, False, False), "tcdmp": (False, True, False),
                  "rdmp": (True, True, False), "dmp_p": (False, False, True), "aldmp": (False, False, False)}
#: Where a case legitimately differs from the embedded demonstration (docs/experiments.md says why):
#: on the lemniscate DMP*_p's QP is feasible at T* with the box inside the ball (v / sqrt(3),
#: a / sqrt(3) per axis), so it keeps the limits (25); on the insertion it is not, and the
#: authors' per-axis bounds, which the norms exceed by up to sqrt(3), are used.
DIFFERS_FIG09 = {"lemniscate with a pause and tremor": {"dmp_p": (False, True, True)}}
#: Fig. 19b on the embedded insertion demonstration: (reversibility, task completion, guidance).
#: RDMP never leaves its rest there (dy/dx = 0), so its reference has nothing to reverse; ALDMP's
#: reference ends 10.5 mm above the hole (its DMP at lambda = L) and the soft arm (300 N/m) gets
#: the hand only to 5.9 mm: 67 % complete (docs/experiments.md, Fig. 18-19).
EXPECTED_FIG19 = {"gdmp": (True, True, True), "rdmp": (False, False, False), "ssdmp": (False, True, False),
                  "aldmp": (True, False, True), "dmp": (False, True, False), "gc": (True, True, True)}
#: Where a case legitimately differs (docs/experiments.md says why):
#: - the classical DMP replays the demonstration's timing: with an 8 s pause over the hole its
#:   clock needs 17 s, past the time limit (the paper's "managing pausing intervals"); on the
#:   embedded demonstration it arrives at 10.8 s;
#: - ALDMP's DMP at lambda = L comes close enough to the goal on these demonstrations that every
#:   arm completes (the shortfall is the embedded demonstration's: its final approach);
#: - SSDMP on the lemniscate: the stiff arm (2000 N/m) runs ahead of the replayed timing (the 2 s
#:   pause at the crossing), its pull points against the DMP's tangent on the loop, nu* = 0, and the
#:   DMP stops 7.6 cm from the goal: 42 % complete.
DIFFERS_FIG19 = {"longer pause (8 s over the hole)": {"dmp": (False, False, False), "aldmp": (True, True, True)},
                 "lemniscate with a pause and tremor": {"aldmp": (True, True, True), "ssdmp": (False, False, False)}}
#: Fig. 20b's third row on the embedded welding demonstration: every trade-off holds.
EXPECTED_FIG20 = (True, True, True, True)

#: The partial last chords: Delta such that the demonstration's final point lies 0.70 Delta past
#: the last spatial sample (0.14 Delta for the insertion at 6 mm, 0.42 Delta for the welding).
PARTIAL = {"insertion": 0.00555, "welding": 0.0052}


def demo(kind, **options):
    d = make_demo(kind, **options)
    return d.t, d.y


def last_chord(t, y, delta):
    """The final point's distance past the last spatial sample, in units of ``delta``."""
    samples = spatial_sampling(t, y, delta)
    return float(np.linalg.norm(y[-1] - np.asarray(samples.y)[int(samples.count) - 1])) / delta


INSERTION_CASES = {
    "longer pause (8 s over the hole)": (lambda: demo("insertion", pause=8.0), 0.006),
    "partial last chord (0.70 Delta)": (lambda: demo("insertion"), PARTIAL["insertion"]),
    "lemniscate with a pause and tremor": (lambda: demo("lemniscate"), 0.006),
}
WELDING_CASES = {
    "longer pauses (3 s at each corner)": (lambda: demo("welding", tremor=0.0, pause=3.0), 0.006),
    "partial last chord (0.70 Delta)": (lambda: demo("welding", tremor=0.0), PARTIAL["welding"]),
    "lemniscate with a pause and tremor": (lambda: demo("lemniscate"), 0.006),
}


def test_the_partial_cases_end_seven_tenths_of_a_chord_short():
    for kind, delta in PARTIAL.items():
        t, y = demo(kind, **({"tremor": 0.0} if kind == "welding" else {}))
        assert abs(last_chord(t, y, delta) - 0.70) < 0.01, kind


@pytest.mark.parametrize("case", list(INSERTION_CASES))
def test_fig09c_holds_beyond_the_embedded_demonstration(case):
    make, delta = INSERTION_CASES[case]
    t, y = make()
    result, trajectories = fig09.compare(t, y, delta, 0.3, 1.0, intervals=1000)
    # one task: every method is measured against the demonstration's final point, which the
    # GDMP's path ends at exactly (append_last)
    np.testing.assert_allclose(result["goal"], y[-1])
    np.testing.assert_allclose(np.asarray(trajectories["gdmp"].y[-1]), y[-1], atol=1e-6)
    assert np.isfinite(result["methods"]["gdmp"]["T_f"])
    table = {name: tuple(row.values()) for name, row in result["table"].items()}
    expected = {**EXPECTED_FIG09, **DIFFERS_FIG09.get(case, {})}
    assert {name: table[name] for name in expected} == expected, case
    box_in_ball = result["notes"]["dmp_p_bounds"].startswith("v/sqrt(3)")
    assert box_in_ball == ("dmp_p" in DIFFERS_FIG09.get(case, {})), result["notes"]


@pytest.mark.parametrize("case", list(INSERTION_CASES))
def test_fig19b_holds_beyond_the_embedded_demonstration(case):
    make, delta = INSERTION_CASES[case]
    t, y = make()
    result, _, _ = fig18.compare(t, y, delta, duration=14.0)
    np.testing.assert_allclose(result["start"], y[0])
    np.testing.assert_allclose(np.mean(result["holes"], axis=0), y[-1])
    table = {name: tuple(row.values()) for name, row in result["table"].items()}
    expected = {**EXPECTED_FIG19, **DIFFERS_FIG19.get(case, {})}
    assert {name: table[name] for name in expected} == expected, case


@pytest.mark.parametrize("case", list(WELDING_CASES))
def test_fig20_holds_beyond_the_embedded_demonstration(case):
    make, delta = WELDING_CASES[case]
    t, y = make()
    result = fig20.compare(t, y, delta, duration=10.0, humans=fig20.HUMANS[:1], seeds=(0, 1))
    np.testing.assert_allclose(result["goal"], y[-1])
    assert tuple(result["table"].values()) == EXPECTED_FIG20, case
