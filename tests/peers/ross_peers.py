"""ROSS (ross-rotordynamics) on rotorwatch's twin with linear bearings: the fixture for tests/peers_ross.rs.

The model is tests/peers/twin_linear.toml built in ROSS: 11 Timoshenko elements (Cowper shear
coefficient) of a 10 mm steel shaft, rigid disks (0.49 kg, 80 mm OD, 10 mm bore) on nodes 5 and 8,
bearings of 1e7 N/m on nodes 3 and 10, each in series with a 1 kg pedestal on 5e7 N/m (ROSS n_link
and PointMass), stiffness-proportional shaft damping with rotorwatch's calibrated beta, pedestal
dampers for a 2 % seat ratio. ROSS's mode list holds torsional and axial roots too: lateral modes
are picked by the share of their shape in x, y and the two tilts. ROSS's run_static always uses
rigid bearings, so the static sag is compared relative to the line through the bearings (the two
supports make the shaft statically determinate, so that sag does not depend on their stiffness).

Usage: python tests/peers/ross_peers.py OUT_DIR   (writes OUT_DIR/ross_twin.json)
"""
import json
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore")
import ross as rs  # noqa: E402

NODES = 12
BETA_S = float(sys.argv[2]) if len(sys.argv) > 2 else 3.800320e-5
RPMS_MODES = [0.0, 3000.0]
RPMS_UNBALANCE = [1000.0, 2000.0, 3000.0]


def build():
    steel = rs.Material(name="rw_steel", rho=7850.0, E=2.11e11, Poisson=0.3)
    le = 0.45 / 11
    shaft = [
        rs.ShaftElement(L=le, idl=0.0, odl=0.010, material=steel, shear_method_calc="cowper", beta=BETA_S)
        for _ in range(11)
    ]
    ro, ri, m = 0.040, 0.005, 0.49
    t = m / (7850.0 * np.pi * (ro**2 - ri**2))
    ip = 0.5 * m * (ro**2 + ri**2)
    idd = 0.5 * ip + m * t**2 / 12.0
    disks = [rs.DiskElement(n=4, m=m, Id=idd, Ip=ip), rs.DiskElement(n=7, m=m, Id=idd, Ip=ip)]
    cp = 2.0 * 0.02 * np.sqrt(5e7 * 1.0)
    bearings = [
        rs.BearingElement(n=2, kxx=1e7, cxx=0.0, kzz=1e7, n_link=12),
        rs.BearingElement(n=9, kxx=1e7, cxx=0.0, kzz=1e7, n_link=13),
        rs.BearingElement(n=12, kxx=5e7, cxx=cp),
        rs.BearingElement(n=13, kxx=5e7, cxx=cp),
    ]
    pedestals = [rs.PointMass(n=12, m=1.0), rs.PointMass(n=13, m=1.0)]
    return rs.Rotor(shaft, disks, bearings, pedestals)


def lateral_modes(rotor, rpm):
    md = rotor.run_modal(rpm * np.pi / 30.0, num_modes=40)
    nd = rotor.number_dof
    out = []
    for k in range(len(md.wd)):
        v = md.evectors[: rotor.ndof, k]
        shaft = np.abs(v[: NODES * nd]) ** 2
        lateral = sum(shaft[i] for i in range(len(shaft)) if i % nd in (0, 1, 3, 4))
        # Overdamped roots (zeta near 1) are not modes.
        if md.wd[k] > 1.0 and md.damping_ratio[k] < 0.95 and lateral > 0.5 * shaft.sum():
            out.append({"freq_hz": float(md.wd[k] / (2 * np.pi)), "whirl": str(md.whirl_direction()[k] if callable(md.whirl_direction) else md.whirl_direction[k]).lower(), "zeta": float(md.damping_ratio[k])})
    return sorted(out, key=lambda m: m["freq_hz"])[:8]


def main():
    out_dir = sys.argv[1]
    rotor = build()
    res = {"ross_version": rs.__version__, "beta_s": BETA_S}
    res["modes"] = {str(int(r)): lateral_modes(rotor, r) for r in RPMS_MODES}
    cs = rotor.run_critical_speed(num_modes=20)
    wn = cs.wd("rpm")
    whirl = [str(w).lower() for w in cs.whirl_direction]
    res["first_forward_critical_rpm"] = float(min(w for w, d in zip(wn, whirl) if d == "forward"))
    nd = rotor.number_dof
    amp = {}
    for rpm in RPMS_UNBALANCE:
        w = rpm * np.pi / 30.0
        ur = rotor.run_unbalance_response(node=7, unbalance_magnitude=1e-3 * 0.020, unbalance_phase=0.0, frequency=[w])
        x, y = ur.forced_resp[7 * nd + 0, 0], ur.forced_resp[7 * nd + 1, 0]
        amp[str(int(rpm))] = {"x_m": float(abs(x)), "y_m": float(abs(y))}
    res["unbalance_disk2"] = amp
    st = rotor.run_static()
    d = np.asarray(st.deformation, dtype=float)
    chord = d[2] + (d[9] - d[2]) * (7 - 2) / (9 - 2)
    res["static_sag_disk2_m"] = float(d[7] - chord)
    res["static_bearing_loads_n"] = [float(v) for v in st.bearing_forces.values()]
    with open(f"{out_dir}/ross_twin.json", "w") as f:
        json.dump(res, f, indent=1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
