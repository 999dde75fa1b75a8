"""The physics ceilings' bounds (:mod:`smo.ceilings`) against what the cases meet.

For every registered scenario (``models.simulate`` defaults, the observer's model exact)
and every case of every shipped suite (``tuning/suites/*.toml``, with the case's
observer radius/inertia mismatch and torque class), per case the worst wheel of:

* ``plain``: max|Phi| (:func:`smo.conditions.bounds`, the observer's r_hat, J_hat) over
  the plain bound ``mu_max Fz_max r_hat / J_hat``;
* ``ff``: max|omega_dot| (forward difference) over the feedforward bound
  ``max(mu_max Fz_max r_hat / J_hat, max|Cm - T| / J_hat)``;
* ``fz``: the true max Fz over ``Fz_max`` (the bound never sees the true Fz).

Every ratio must stay below ``smo.ceilings.MARGIN``. Usage::

    .venv/bin/python benchmarks/measure_ceilings.py            # all suites
    .venv/bin/python benchmarks/measure_ceilings.py train test # some suites
"""

from __future__ import annotations

import sys

import numpy as np

import models
from smo import ceilings, conditions
from tuning import suite_file as suites


def row(label: str, traj, r_hat, J_hat, net) -> dict:
    b = conditions.bounds(traj, r=r_hat, J=J_hat)
    P = ceilings.perturbation_bound(traj, radius=r_hat, inertia=J_hat)
    P_ff = ceilings.perturbation_bound(
        traj, form="feedforward", radius=r_hat, inertia=J_hat, torque=net
    )
    wdot = np.max(np.abs(np.diff(traj.omega, axis=0) / np.diff(traj.t)[:, None]), axis=0)
    mass, f = ceilings._vehicle(traj)
    fz_max = ceilings.wheel_load_max(mass, ceilings.mu_max(traj), f)
    return {
        "case": label,
        "mass": mass,
        "phi_max": float(b.phi_max.max()),
        "P": float(P[np.argmax(b.phi_max / P)]),
        "plain": float(np.max(b.phi_max / P)),
        "wdot_max": float(wdot.max()),
        "P_ff": float(P_ff[np.argmax(wdot / P_ff)]),
        "ff": float(np.max(wdot / P_ff)),
        "fz": float(np.max(traj.fz.max(axis=0) / fz_max)),
    }


def main(argv: list[str]) -> None:
    import pandas as pd

    rows = []
    for name in models.list_scenarios():
        tr = models.simulate(name)
        rows.append(row(name, tr, tr.radius, tr.inertia, tr.drive_torque - tr.brake_torque))
    for sname in argv or suites.names():
        s = suites.load(sname)
        trajs = s.trajectories()
        for c in s:
            tr = trajs[c.label]
            cm, T = c.torques(tr)
            r_hat = tr.radius * c.mismatch.get("radius", 1.0)
            J_hat = tr.inertia * c.mismatch.get("inertia", 1.0)
            rows.append(row(f"{sname}:{c.label}", tr, r_hat, J_hat, cm - T))
    df = pd.DataFrame(rows)
    pd.set_option("display.width", 200)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(
        f"\nmargin {ceilings.MARGIN}; worst: plain {df.plain.max():.3f} "
        f"({df.case[df.plain.idxmax()]}), ff {df.ff.max():.3f} ({df.case[df.ff.idxmax()]}), "
        f"fz {df.fz.max():.3f} ({df.case[df.fz.idxmax()]})"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
