"""Joint torques and their rates for the iiwa 7: hyper RNEA vs Pinocchio vs nested jvp.

Task: for B samples of a joint trajectory (random Taylor coefficients q, q', ..., q'''' at each
sample, float64, CPU) compute tau, tau' and tau'' of the iiwa 7 (``torch_hyper.robots.iiwa7()``,
inertias from its URDF).

Methods (all in this process, interleaved, minimum of the rounds, ``--threads 1``):

* ``hyper``: for tau the public plain API ``model.inverse_dynamics(q, qd, qdd)`` (the dedicated
  plain kernel, ``dynamics/_plain.py``); for tau' and tau'' ``model.inverse_dynamics_coeffs(
  qc[:K+1])`` with K = 3, 4 (RNEA in truncated Taylor arithmetic; one pass gives tau and its
  K-2 derivatives);
* ``pinocchio``: a Python loop over the samples, ``pin.rnea`` for tau; for tau' also
  ``pin.computeRNEADerivatives`` and the chain rule ``dtau/dq q' + dtau/dv q'' + M q'''`` by
  hand (numpy); tau'' is not available from Pinocchio;
* ``jvp``: a batched plain-torch RNEA (written here: body-frame Newton-Euler with explicit
  accelerations) along the Taylor polynomial of each sample, differentiated by nested
  ``torch.func.jvp`` (1 level for tau', 2 for tau'');
* ``kin4``: the order-4 kinematic hyper-state of the same arm,
  ``iiwa7().screw_chain.hyper_state(q)`` (Theorem 2), the reference for the target ratio
  (timed in the same interleaved rounds as the others, so the ratio sees the same load).

The agreement of every method with ``hyper`` (max relative error) is printed. The results go to
``benchmarks/results/dynamics.json`` (README table).

Usage::

    python benchmarks/bench_dynamics.py                    # B = 1, 1e4, 1e5
    python benchmarks/bench_dynamics.py --sizes 1 1000     # quick
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

import torch_hyper as th
from torch_hyper import dynamics
from torch_hyper.robots import iiwa7

SIZES = (1, 10_000, 100_000)
QUANTITIES = {2: "tau", 3: "tau'", 4: "tau''"}


def plain_rnea(cst, q, qd, qdd):
    """Batched plain-torch RNEA: q, qd, qdd (B, n) -> tau (B, n). Body frames, no series."""
    b, n = q.shape
    z = q.new_zeros(b, 3)
    ws, wds, acs, rots = [], [], [], []
    fs, ns = [], []
    for i in range(n):
        a = cst.axis[i]
        s, c = torch.sin(q[:, i]), torch.cos(q[:, i])
        rot = (
            cst.rot_tree[i]
            + s[:, None, None] * cst.rot_axis[i]
            + (1 - c)[:, None, None] * cst.rot_axis2[i]
        )  # (B, 3, 3), revolute joints (the iiwa)
        p = cst.parent[i]
        r = cst.pos_tree[i]
        if p < 0:
            wp, wdp, acp = z, z, -cst.gravity.expand(b, 3)
        else:
            wp, wdp, acp = ws[p], wds[p], acs[p]
        rt = rot.mT
        aqd = a * qd[:, i, None]
        w0 = (rt @ wp[..., None])[..., 0]
        w = w0 + aqd
        wd = (rt @ wdp[..., None])[..., 0] + torch.linalg.cross(w0, aqd) + a * qdd[:, i, None]
        rr = r.expand(b, 3)
        lin = acp + torch.linalg.cross(wdp, rr) + torch.linalg.cross(wp, torch.linalg.cross(wp, rr))
        ac = (rt @ lin[..., None])[..., 0]
        h = cst.first_moment[i].expand(b, 3)
        f = (
            cst.mass[i] * ac
            + torch.linalg.cross(wd, h)
            + torch.linalg.cross(w, torch.linalg.cross(w, h))
        )
        iw = (cst.inertia[i] @ w[..., None])[..., 0]
        nn = (cst.inertia[i] @ wd[..., None])[..., 0] + torch.linalg.cross(w, iw)
        nn = nn + torch.linalg.cross(h, ac)
        ws.append(w)
        wds.append(wd)
        acs.append(ac)
        rots.append(rot)
        fs.append(f)
        ns.append(nn)
    taus = [z[:, 0]] * n
    for i in range(n - 1, -1, -1):
        taus[i] = (ns[i] * cst.axis[i]).sum(-1)
        p = cst.parent[i]
        if p >= 0:
            rf = (rots[i] @ fs[i][..., None])[..., 0]
            rn = (rots[i] @ ns[i][..., None])[..., 0]
            fs[p] = fs[p] + rf
            ns[p] = ns[p] + rn + torch.linalg.cross(cst.pos_tree[i].expand(b, 3), rf)
    return torch.stack(taus, -1)


def jvp_method(cst, qc, order):
    """tau and derivatives up to order-2 by nested jvp along each sample's Taylor polynomial."""
    k = qc.shape[0] - 1

    def along(s):  # s (B, 1): time offset from each sample
        q = sum(qc[j] * s**j for j in range(k + 1))
        qd = sum(j * qc[j] * s ** (j - 1) for j in range(1, k + 1))
        qdd = sum(j * (j - 1) * qc[j] * s ** (j - 2) for j in range(2, k + 1))
        return plain_rnea(cst, q, qd, qdd)

    s0 = qc.new_zeros(qc.shape[1], 1)
    ones = torch.ones_like(s0)
    f = along
    for _ in range(order - 2):
        f = (lambda g: lambda s: torch.func.jvp(g, (s,), (ones,))[1])(f)
    return f(s0)


def pin_method(pin, pm, pd, qc, order):
    """tau (order 2) or tau' (order 3) per sample by Pinocchio, chain rule by hand."""
    d = (
        qc[:4] * torch.tensor([1.0, 1.0, 2.0, 6.0], dtype=qc.dtype)[: qc.shape[0], None, None]
    ).numpy()
    out = np.empty(d.shape[1:])
    if order == 2:
        for b in range(d.shape[1]):
            out[b] = pin.rnea(pm, pd, d[0, b], d[1, b], d[2, b])
        return out
    for b in range(d.shape[1]):
        dq, dv, da = pin.computeRNEADerivatives(pm, pd, d[0, b], d[1, b], d[2, b])
        m = np.triu(da) + np.triu(da, 1).T
        out[b] = dq @ d[1, b] + dv @ d[2, b] + m @ d[3, b]
    return out


def rel_err(x, ref) -> float:
    x, ref = np.asarray(x), np.asarray(ref)
    return float(np.abs(x - ref).max() / max(np.abs(ref).max(), 1e-300))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per (B, quantity)")
    ap.add_argument("--no-write", action="store_true", help="do not write results JSON")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    try:
        import pinocchio as pin
    except ImportError:
        pin = None
        print("pinocchio not installed: its column is skipped")
    robot = iiwa7()
    model = dynamics.from_urdf(robot.urdf_path)
    cst = model._consts(torch.device("cpu"))
    chain = robot.screw_chain
    if pin is not None:
        pm = pin.buildModelFromUrdf(str(robot.urdf_path))
        pd = pm.createData()
    print(describe())
    print("task: iiwa 7, float64, CPU; B samples with random q .. q'''' (Taylor coefficients)")
    rows = []
    gen = torch.Generator().manual_seed(0)
    for b in args.sizes:
        qc = torch.randn(5, b, 7, generator=gen, dtype=torch.float64)
        hq = th.HyperTensor(qc)
        for order, name in QUANTITIES.items():
            qk = qc[: order + 1]
            q, qd, qdd = qc[0], qc[1], 2.0 * qc[2]  # derivatives (q'' = 2! q_2)
            fns = {
                "hyper": (
                    (lambda: model.inverse_dynamics(q, qd, qdd))
                    if order == 2
                    else (lambda qk=qk: model.inverse_dynamics_coeffs(qk))
                ),
                "jvp": lambda qk=qk, o=order: jvp_method(cst, qk, o),
                "kin4": lambda: chain.hyper_state(hq),  # timed beside hyper: same load
            }
            if pin is not None and order <= 3:
                fns["pinocchio"] = lambda qk=qk, o=order: pin_method(pin, pm, pd, qk, o)
            best = interleaved_min(fns, args.rounds, args.budget)
            hyper = model.inverse_dynamics_coeffs(qk)[order - 2] * math.factorial(order - 2)
            errs = {"jvp": rel_err(jvp_method(cst, qk, order), hyper)}
            if "pinocchio" in fns:
                errs["pinocchio"] = rel_err(pin_method(pin, pm, pd, qk, order), hyper)
            row = {
                "B": b,
                "quantity": name,
                "hyper_s": best["hyper"],
                "hyper": fmt_time(best["hyper"]),
                "per_sample": fmt_time(best["hyper"] / b),
                "jvp": fmt_time(best["jvp"]),
                "jvp_ratio": f"{best['jvp'] / best['hyper']:.1f}x",
                "pinocchio": fmt_time(best["pinocchio"]) if "pinocchio" in best else "n/a",
                "pin_ratio": (
                    f"{best['pinocchio'] / best['hyper']:.1f}x" if "pinocchio" in best else "n/a"
                ),
                "kin4": fmt_time(best["kin4"]),
                "vs_kin4": f"{best['hyper'] / best['kin4']:.1f}x",
                "max_rel_err": {k: f"{v:.1e}" for k, v in errs.items()},
            }
            rows.append(row)
            print(
                f"B={b:>6} {name:6} hyper {row['hyper']:>10} ({row['per_sample']}/sample) | "
                f"jvp {row['jvp']:>10} ({row['jvp_ratio']}) | pinocchio {row['pinocchio']:>10} "
                f"({row['pin_ratio']}) | kin4 {row['kin4']} (hyper/kin4 {row['vs_kin4']}) | "
                f"rel err {row['max_rel_err']}",
                flush=True,
            )
    cols = [
        ("B", "B"),
        ("", "quantity"),
        ("hyper", "hyper"),
        ("per sample", "per_sample"),
        ("Pinocchio loop", "pinocchio"),
        ("Pinocchio / hyper", "pin_ratio"),
        ("nested jvp", "jvp"),
        ("jvp / hyper", "jvp_ratio"),
        ("order-4 kinematics", "kin4"),
        ("hyper / kinematics", "vs_kin4"),
    ]
    md = table(rows, cols)
    print(md)
    if not args.no_write:
        cmd = "python benchmarks/bench_dynamics.py " + " ".join(
            sys.argv[1:] if argv is None else argv
        )
        path = write_results("dynamics", rows, markdown=md, command=cmd.strip())
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
