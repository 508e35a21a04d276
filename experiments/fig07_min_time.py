"""Fig. 7-8: minimum-time phases of the embedded demonstration on the Panda (Sect. 5).

Three scenarios: (a) the phase limits (24) of the
authors' code (sdot <= 0.5 m/s, |sddot| <= 10 m/s^2, |sdddot| <= 100 m/s^3), giving gamma_s;
(b) the Panda joint limits (26), gamma_q; (c) both, gamma_qs. Writes the phase profiles (Fig. 7),
the normalised profiles of each scenario (Fig. 8) and a JSON with T_f, the reduction against
the demonstration's own timing, the share of the time some limit is active, and which joints
bind.

Usage: python experiments/fig07_min_time.py
"""

import numpy as np
import jax.numpy as jnp
from _common import out_path, write_json

from gdmp_jax.demos import make_demo
from gdmp_jax.primitives.gdmp import fit_model, with_joint_path
from gdmp_jax.min_time import binding, limits, min_time_phase
from gdmp_jax.path import evaluate
from gdmp_jax.phase import original_phase
from gdmp_jax.plots import plot_constraint_ratios, plot_phase_profiles
from gdmp_jax.robot.panda import QDDOT_MAX, QDOT_MAX

PHASE = {"sdot": 0.5, "sddot": 10.0, "sdddot": 100.0}
JOINTS = {"joint_v": QDOT_MAX, "joint_a": QDDOT_MAX}
SCENARIOS = {"gamma_s (24)": PHASE, "gamma_q (26)": JOINTS, "gamma_qs (24)+(26)": {**PHASE, **JOINTS}}


def joints_that_bind(result, joints, threshold=0.99) -> dict:
    """Joint numbers (1-7) whose velocity or acceleration reaches ``threshold`` of its limit."""
    s, sdot, sddot = (jnp.asarray(x) for x in (result.s, result.sdot, result.sddot))
    _, dq, ddq = evaluate(joints, s, order=2)
    velocity = np.abs(np.asarray(dq * sdot[:, None])) / QDOT_MAX
    acceleration = np.abs(np.asarray(ddq * sdot[:, None] ** 2 + dq * sddot[:, None])) / QDDOT_MAX
    return {"velocity": [int(k) + 1 for k in np.flatnonzero(velocity.max(0) >= threshold)],
            "acceleration": [int(k) + 1 for k in np.flatnonzero(acceleration.max(0) >= threshold)]}


def main() -> None:
    demo = make_demo("insertion")
    model = with_joint_path(fit_model(demo.t, demo.y, 0.006))
    original = original_phase(model.samples)
    T_demo = float(original.t[-1] - original.t[0])
    phases = {"gamma (demonstration)": (original.t, original.s)}
    summary, figures = {"T_demonstration_s": T_demo}, []
    for i, (name, kwargs) in enumerate(SCENARIOS.items()):
        result = min_time_phase(model.path, limits(**kwargs), joint_path=model.joints)
        phases[name] = (result.t, result.s)
        figures.append(plot_constraint_ratios(result, out_path(f"fig08_ratios_{'abc'[i]}.png"), title=f"normalised profiles, {name}"))
        summary[name] = {"T_f_s": float(result.T_f), "reduction": 1 - float(result.T_f) / T_demo,
                         "max_ratio": float(result.max_ratio), "some_limit_active": binding(result)["any"],
                         "binding_joints": joints_that_bind(result, model.joints) if "joint_v" in kwargs else {}}
    figures.insert(0, plot_phase_profiles(phases, out_path("fig07_phase_profiles.png")))
    write_json("fig07_min_time.json", {"limits": {"phase": PHASE, "joints": "Panda (facts.md section 3)"},
                                       "figures": figures, **summary})


if __name__ == "__main__":
    main()
