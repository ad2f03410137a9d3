"""Order-4 end-effector hyper-state of the iiwa 7 URDF: pk bridge vs screw path vs nested jvp.

For B time samples of the paper's trajectory q_k(t) = delta_k sin t cos t (Section VI), float64,
CPU, it times

  (a) ``torch_hyper.pk.hyper_states``: pk's own FK run on HyperTensors (all frames, then the
      flange is normalised),
  (b) ``torch_hyper.pk.screw_chain_from_pk(chain).hyper_state(q)``: Theorem 2 (eq. (48)) on the
      screws read from the same pk chain,
  (c) nested ``torch.func.jvp`` (four levels) through pk's real-valued FK
      (``forward_kinematics_tensor(..., analytical_grad=False)``), the exact alternative a pk
      user has; it yields the flange pose's derivatives 0..4 (the same information as h),

and prints best-of-N wall times, ratios and the largest disagreement of (a) and (b) with (c).

Usage: python benchmarks/bench_pk.py [--sizes 1 100 10000] [--repeats 3] [--threads N]
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from _common import describe

import torch_hyper.pk as thpk
from torch_hyper import HyperTensor
from torch_hyper.robots import iiwa7

ORDER = 4
DELTA = torch.tensor(
    [math.pi / 6, math.pi / 4, math.pi, math.pi, math.pi / 3, math.pi / 3, -math.pi / 3],
    dtype=torch.float64,
)


def trajectory(t: torch.Tensor) -> torch.Tensor:
    """(B,) -> (B, 7): q = delta sin t cos t = delta/2 sin 2t."""
    return 0.5 * DELTA * torch.sin(2 * t).unsqueeze(-1)


def trajectory_coeffs(t: torch.Tensor) -> torch.Tensor:
    """(K+1, B, 7) normalised Taylor coefficients of the trajectory, in closed form."""
    j = torch.arange(ORDER + 1, dtype=torch.float64).reshape(-1, 1, 1)
    fact = torch.tensor([math.factorial(k) for k in range(ORDER + 1)], dtype=torch.float64)
    s = torch.sin(2 * t.reshape(1, -1, 1) + j * math.pi / 2)
    return 0.5 * DELTA * 2.0**j * s / fact.reshape(-1, 1, 1)


def nested_jvp_pose_derivatives(chain, t: torch.Tensor, ee: int) -> torch.Tensor:
    """(K+1, B, 4, 4) derivatives 0..K of the flange pose by nested forward-mode AD."""
    ones = torch.ones_like(t)

    def level0(s: torch.Tensor) -> torch.Tensor:
        return chain.forward_kinematics_tensor(trajectory(s), analytical_grad=False)[ee][None]

    f = level0
    for _ in range(ORDER):
        # each level returns all derivatives so far plus one more, from a single jvp
        def nxt(s: torch.Tensor, prev=f) -> torch.Tensor:
            primal, tangent = torch.func.jvp(prev, (s,), (ones,))
            return torch.cat([primal, tangent[-1:]], 0)

        f = nxt
    return f(t)


def best_time(fn, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def machine() -> str:
    return describe()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 10_000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    robot = iiwa7()
    chain = robot.chain
    ee = chain.frame_to_idx["iiwa_link_ee"]
    screws = thpk.screw_chain_from_pk(chain)
    print(f"machine: {machine()}")
    print(f"iiwa 7 R800 URDF, order {ORDER}, float64, best of {args.repeats}\n")
    head = (
        f"{'B':>7} {'(a) bridge':>12} {'(b) screws':>12} {'(c) jvp':>12} "
        f"{'c/a':>8} {'c/b':>8} {'a/b':>8} {'err a':>9} {'err b':>9}"
    )
    print(head)
    for b in args.sizes:
        t = torch.linspace(0.0, 2 * math.pi, b, dtype=torch.float64)
        q = HyperTensor.from_coeffs(trajectory_coeffs(t))

        def run_a(q=q):
            return thpk.hyper_states(chain, q, "iiwa_link_ee")["iiwa_link_ee"]

        def run_b(q=q):
            return screws.hyper_state(q)

        def run_c(t=t):
            return nested_jvp_pose_derivatives(chain, t, ee)

        ta, ha = best_time(run_a, args.repeats)
        tb, hb = best_time(run_b, args.repeats)
        tc, dc = best_time(run_c, max(1, args.repeats if b < 10_000 else 1))
        scale = dc.abs().amax(dim=(1, 2, 3), keepdim=True).clamp(min=1.0)
        err_a = float(((ha.transform.derivatives() - dc).abs() / scale).max())
        err_b = float(((hb.transform.derivatives() - dc).abs() / scale).max())
        print(
            f"{b:>7} {ta * 1e3:>10.2f}ms {tb * 1e3:>10.2f}ms {tc * 1e3:>10.2f}ms "
            f"{tc / ta:>7.1f}x {tc / tb:>7.1f}x {ta / tb:>7.1f}x {err_a:>9.1e} {err_b:>9.1e}"
        )
    print("\nerr: max |derivative - nested jvp| / max(1, max |nested jvp|) per order, j = 0..4")


if __name__ == "__main__":
    main()
