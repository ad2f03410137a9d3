"""torch_hyper.pk bridge: pk's own FK on HyperTensors, and the screw path from pk chains.

Every derivative is checked against nested ``torch.func.jvp`` through pk's real-valued FK along
trajectories whose Taylor coefficients are known in closed form (tests/pk_models.py).
"""

from __future__ import annotations

import math

import pytest
import pytorch_kinematics as pk
import torch

import torch_hyper
import torch_hyper.pk as thpk
from tests._refs import nested_jvp_derivatives
from tests.pk_models import (
    MJCF_MODEL,
    SDF_MODEL,
    Trajectory,
    random_tree_urdf,
)
from torch_hyper import HyperTensor
from torch_hyper.robots import iiwa7

RTOL = 1e-10


def _chain(name: str) -> pk.Chain:
    if name == "iiwa7":
        return iiwa7().chain
    if name == "random_tree":
        return thpk.build_chain_from_urdf(random_tree_urdf(0))
    if name == "mjcf":
        return thpk.build_chain_from_mjcf(MJCF_MODEL)
    if name == "sdf":  # pk's own SDF reader (float32 geometry, moved to float64)
        # pk's SDF reader mixes explicit float32 with default-dtype tensors; build it under its
        # own float32 default so the test does not depend on the suite's default dtype.
        previous = torch.get_default_dtype()
        torch.set_default_dtype(torch.float32)
        try:
            sdf_chain = pk.build_chain_from_sdf(SDF_MODEL)
        finally:
            torch.set_default_dtype(previous)
        return sdf_chain.to(dtype=torch.float64)
    raise KeyError(name)


CHAINS = ["iiwa7", "random_tree", "mjcf", "sdf"]
TIMES = torch.tensor([-0.8, -0.1, 0.35, 0.9], dtype=torch.float64)


def _pk_fk_all(chain: pk.Chain, q):
    """Unmodified pk call returning every frame (SerialChain needs end_only=False)."""
    if isinstance(chain, pk.SerialChain):
        return chain.forward_kinematics(q, end_only=False)
    return chain.forward_kinematics(q)


def _plain_fk(chain: pk.Chain, traj: Trajectory):
    return lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False)


def _assert_close(got: torch.Tensor, ref: torch.Tensor, what: str) -> None:
    scale = max(1.0, float(ref.abs().max()))
    err = float((got - ref).abs().max())
    assert err <= RTOL * scale, f"{what}: error {err:.3e} vs scale {scale:.3e}"


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("name", CHAINS)
def test_all_frames_match_nested_jvp(name: str, order: int) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=order)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, order))
    got = thpk.forward_kinematics(chain, q)
    ref = nested_jvp_derivatives(_plain_fk(chain, traj), TIMES, order)
    assert list(got) == chain.get_frame_names(exclude_fixed=False)  # pk's own dict order
    for frame, g in got.items():
        i = chain.frame_to_idx[frame]
        assert isinstance(g, HyperTensor) and g.shape == (len(TIMES), 4, 4) and g.order == order
        for j in range(order + 1):
            _assert_close(g.derivative(j), ref[j][i], f"{name}/{frame} derivative {j}")


def test_batch_shapes_and_frame_selection() -> None:
    chain = _chain("random_tree")
    traj = Trajectory.random(chain.n_joints, seed=7)
    t = torch.linspace(-1, 1, 6, dtype=torch.float64)
    qc = traj.coeffs(t, 3)
    flat = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    q23 = HyperTensor.from_coeffs(qc.reshape(4, 2, 3, chain.n_joints))
    got = thpk.forward_kinematics(chain, q23, frames=["tool_a", "link_6"])
    assert list(got) == ["tool_a", "link_6"]
    for k, v in got.items():
        assert v.shape == (2, 3, 4, 4)
        assert torch.equal(v.coeffs.reshape(4, 6, 4, 4), flat[k].coeffs)
    one = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc[:, 2]), frames="tool_b")
    assert one["tool_b"].shape == (4, 4)
    assert torch.equal(one["tool_b"].coeffs, flat["tool_b"].coeffs[:, 2])


@pytest.mark.parametrize("name", CHAINS)
def test_unmodified_pk_calls_under_lift(name: str) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=11)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 4))
    bridge = thpk.forward_kinematics(chain, q, method="lift")
    with torch_hyper.lift(4):
        tfs = _pk_fk_all(chain, q)
        stacked = chain.forward_kinematics_tensor(q, analytical_grad=False)
        default = chain.forward_kinematics_tensor(q)  # analytical_grad=True, see test below
        single = _pk_fk_all(chain, q[1])
    assert list(tfs) == list(bridge)
    for k, tf in tfs.items():
        i = chain.frame_to_idx[k]
        m = tf.get_matrix()
        assert isinstance(m, HyperTensor) and m.shape == (len(TIMES), 4, 4)
        assert torch.equal(m.coeffs, bridge[k].coeffs)
        assert torch.equal(stacked[i].coeffs, bridge[k].coeffs)
        assert torch.equal(default[i].coeffs, bridge[k].coeffs)
        assert torch.equal(single[k].get_matrix().coeffs[:, 0], bridge[k].coeffs[:, 1])


def test_serial_chain_forward_kinematics_under_lift() -> None:
    robot = iiwa7()
    traj = Trajectory.random(7, seed=5)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 4))
    bridge = thpk.forward_kinematics(robot.chain, q, method="lift")
    with torch_hyper.lift(4):
        end = robot.chain.forward_kinematics(q)
        every = robot.chain.forward_kinematics(q, end_only=False)
    assert torch.equal(end.get_matrix().coeffs, bridge["iiwa_link_ee"].coeffs)
    assert set(every) == set(bridge)
    for k in every:
        assert torch.equal(every[k].get_matrix().coeffs, bridge[k].coeffs)


def test_serial_chain_jacobian_under_lift_matches_nested_jvp() -> None:
    robot = iiwa7()
    traj = Trajectory.random(7, seed=9)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 2))
    with torch_hyper.lift(2):
        jac = robot.chain.jacobian(q)
    ref = nested_jvp_derivatives(lambda s: robot.chain.jacobian(traj(s)), TIMES, 2)
    for j in range(3):
        _assert_close(jac.derivative(j), ref[j], f"jacobian derivative {j}")


# ---------------------------------------------------------------------------------------------
# Screw path
# ---------------------------------------------------------------------------------------------


def _serial_sub_chains(chain: pk.Chain):
    """Every frame whose path from the root has a moving joint, as a pk SerialChain."""
    joint_names = chain.get_joint_parameter_names()
    for name in chain.get_frame_names(exclude_fixed=False):
        sub = pk.SerialChain(chain, name, dtype=chain.dtype)
        if sub.n_joints == 0:
            continue
        cols = [joint_names.index(j) for j in sub.get_joint_parameter_names()]
        yield name, sub, cols


# Not "sdf": pk's SDF reader normalises axes in float32, so in float64 its axes are not unit
# vectors and pk's own FK is rigid only to ~1e-7 (measured 1.7e-7 relative against the screw
# path, which normalises in float64) -- the reason for the exact URDF/MJCF loaders.
@pytest.mark.parametrize("name", ["iiwa7", "random_tree", "mjcf"])
def test_screw_path_matches_pk_path_on_every_serial_sub_chain(name: str) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=13)
    qc = traj.coeffs(TIMES, 4)
    tree_states = thpk.hyper_states(chain, HyperTensor.from_coeffs(qc))
    count = 0
    for frame, sub, cols in _serial_sub_chains(chain):
        q_sub = HyperTensor.from_coeffs(qc[..., cols])
        screw = thpk.screw_chain_from_pk(sub).hyper_state(q_sub)
        via_sub = thpk.hyper_states(sub, q_sub)[frame]
        for ref, what in [(tree_states[frame], "tree"), (via_sub, "serial")]:
            _assert_close(screw.coeffs, ref.coeffs, f"{name}/{frame} h vs {what}")
            _assert_close(screw.pose, ref.pose, f"{name}/{frame} pose vs {what}")
        count += 1
    assert count >= 4


def test_screw_path_with_tool_offset() -> None:
    robot = iiwa7()
    rot = pk.quaternion_to_matrix(torch.tensor([0.8, 0.1, -0.3, 0.5], dtype=torch.float64))
    rot = rot / torch.linalg.det(rot) ** (1 / 3)
    tool = pk.Transform3d(rot=rot, pos=[0.01, -0.02, 0.15], dtype=torch.float64)
    traj = Trajectory.random(7, seed=17)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 4))
    ref = thpk.hyper_states(robot.chain, q)["iiwa_link_ee"]
    for t in [tool, tool.get_matrix()[0], torch.tensor([0.01, -0.02, 0.15])]:
        hs = thpk.screw_chain_from_pk(robot.chain, tool=t).hyper_state(q)
        tm = t.get_matrix()[0] if isinstance(t, pk.Transform3d) else None
        if tm is None:
            tm = t if t.shape == (4, 4) else torch.eye(4, dtype=torch.float64)
            if t.shape == (3,):
                tm[:3, 3] = t
        # h = g~ g^-1 does not see a fixed tool offset; the pose does
        _assert_close(hs.coeffs, ref.coeffs, "tool h")
        _assert_close(hs.pose, ref.pose @ tm.to(torch.float64), "tool pose")


def test_screw_chain_matches_iiwa7_datasheet_axes() -> None:
    sc = iiwa7().screw_chain
    ax = torch.tensor(
        [[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]],
        dtype=torch.float64,
    )
    assert torch.equal(sc.axes, ax)
    # moments u0 = p x u of axes 2, 4, 6 at heights 0.34, 0.74, 1.14 m
    mom = sc.screws()[:, 3:]
    assert torch.allclose(mom[[1, 3, 5], 0], torch.tensor([-0.34, 0.74, -1.14]).double())
    assert torch.allclose(sc.home[:3, 3], torch.tensor([0, 0, 1.266]).double(), atol=1e-15)


def test_screw_chain_rejects_trees() -> None:
    with pytest.raises(ValueError, match=r"branches at frame 'link_1'.*Pick an end frame"):
        thpk.screw_chain_from_pk(_chain("random_tree"))
    with pytest.raises(ValueError, match="no moving joint"):
        chain = _chain("random_tree")
        thpk.screw_chain_from_pk(pk.SerialChain(chain, "base", dtype=chain.dtype))
    with pytest.raises(TypeError, match="pytorch_kinematics Chain"):
        thpk.screw_chain_from_pk("iiwa")


# ---------------------------------------------------------------------------------------------
# Gradients through the bridge
# ---------------------------------------------------------------------------------------------


def _loss_from_derivatives(d3: torch.Tensor, d4: torch.Tensor) -> torch.Tensor:
    # squared jerk and snap of every frame's pose entries: an order-4 smoothness objective
    return (d3**2).sum() + 0.1 * (d4**2).sum()


def _hyper_loss(chain: pk.Chain, traj: Trajectory, route: str) -> torch.Tensor:
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 4))
    if route == "bridge":
        t = thpk.forward_kinematics_tensor(chain, q)
    else:  # unmodified pk call under lift
        with torch_hyper.lift(4):
            tfs = _pk_fk_all(chain, q)
        t = torch.stack([tf.get_matrix() for tf in tfs.values()])
    return _loss_from_derivatives(t.derivative(3), t.derivative(4))


@pytest.mark.parametrize("route", ["bridge", "unmodified"])
@pytest.mark.parametrize("name", ["random_tree", "iiwa7"])
def test_gradients_of_order4_loss(name: str, route: str) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=21, degree=4, requires_grad=True)
    params = (traj.theta, traj.amp)
    loss = _hyper_loss(chain, traj, route)
    grads = torch.autograd.grad(loss, params)

    # nested autograd: reverse mode over four nested forward-mode time derivatives of pk's FK
    d = nested_jvp_derivatives(_plain_fk(chain, traj), TIMES, 4)
    ref_loss = _loss_from_derivatives(d[3], d[4])
    _assert_close(loss.detach(), ref_loss.detach(), "loss")
    ref_grads = torch.autograd.grad(ref_loss, params)
    for g, r in zip(grads, ref_grads):
        _assert_close(g, r, f"{name}/{route} grad vs nested autograd")

    # central finite differences of the same (hyper) loss along random parameter directions
    # (float64); every component is already checked against nested autograd above
    eps = 1e-6
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        dirs = [torch.randn(p.shape, generator=gen, dtype=torch.float64) for p in params]
        with torch.no_grad():
            for p, v in zip(params, dirs):
                p.add_(eps * v)
            lp = _hyper_loss(chain, traj, route)
            for p, v in zip(params, dirs):
                p.sub_(2 * eps * v)
            lm = _hyper_loss(chain, traj, route)
            for p, v in zip(params, dirs):
                p.add_(eps * v)
        fd = float((lp - lm) / (2 * eps))
        exact = float(sum((g * v).sum() for g, v in zip(grads, dirs)))
        assert abs(fd - exact) <= 1e-7 * max(1.0, abs(exact)), (name, route, fd, exact)


def test_screw_path_gradient_matches_bridge() -> None:
    robot = iiwa7()
    traj = Trajectory.random(7, seed=23, degree=4, requires_grad=True)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 4))
    a = robot.screw_chain.hyper_state(q).a(4).pow(2).sum()
    b = thpk.hyper_states(robot.chain, q, "iiwa_link_ee")["iiwa_link_ee"].a(4).pow(2).sum()
    ga = torch.autograd.grad(a, traj.theta, retain_graph=True)[0]
    gb = torch.autograd.grad(b, traj.theta)[0]
    _assert_close(ga, gb, "screw vs bridge gradient")


def test_analytical_grad_path_is_not_taken_under_lift() -> None:
    # pk's default analytical_grad=True runs FK on q.detach(); with hyper inputs that would drop
    # the coefficients' graph. Under lift the HyperTensor reports requires_grad=False.
    chain = _chain("iiwa7")
    qc = torch.randn(5, 3, 7, dtype=torch.float64, requires_grad=True)
    q = HyperTensor.from_coeffs(qc)
    with torch_hyper.lift(4):
        assert not q.requires_grad
        m = chain.forward_kinematics_tensor(q)
    assert m.coeffs.requires_grad
    assert q.coeffs.requires_grad


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------


def test_uncovered_pk_calls_raise_clearly() -> None:
    chain = _chain("iiwa7")
    q = HyperTensor.from_coeffs(torch.rand(5, 3, 7, dtype=torch.float64))
    # pk FK outside lift: pk writes hyper values into plain buffers -> refused, not truncated
    with pytest.raises(TypeError, match=r"cannot write a HyperTensor into a plain tensor.*lift"):
        chain.forward_kinematics(q)
    with torch_hyper.lift(4):
        tf = chain.forward_kinematics(q)
        # a pk function outside the covered set fails naming what it needed (so3_log_map
        # branches on a Python float of its input)
        with pytest.raises(NotImplementedError, match=r"torch_hyper: .*drop its derivatives"):
            pk.so3_log_map(tf.get_matrix()[:, :3, :3])


@pytest.mark.parametrize(
    "convert",
    [
        pk.matrix_to_quaternion,
        lambda m: pk.matrix_to_euler_angles(m, "XYZ"),
        pk.matrix_to_axis_angle,
        lambda m: pk.quaternion_to_axis_angle(pk.matrix_to_quaternion(m)),
        pk.matrix_to_rotation_6d,
    ],
    ids=["quaternion", "euler", "axis_angle", "quat_to_axis_angle", "rotation_6d"],
)
def test_pk_rotation_conversions_of_hyper_poses_match_nested_jvp(convert) -> None:
    """pk's rotation conversions (max/argmax selections, masked sqrt, atan2) on a lifted FK,
    against nested jvp through pk's plain functions, order 4."""
    chain = _chain("iiwa7")
    qc = torch.rand(5, 3, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    with torch_hyper.lift(4):
        rot = chain.forward_kinematics(HyperTensor.from_coeffs(qc)).get_matrix()[:, :3, :3]
        got = convert(rot).derivatives()

    def plain(t):
        q = sum(qc[j] * t**j for j in range(5))
        return convert(chain.forward_kinematics(q).get_matrix()[:, :3, :3])

    want = torch.stack(nested_jvp_derivatives(plain, torch.zeros((), dtype=torch.float64), 4))
    torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10 * float(want.abs().max()))


def test_bridge_input_errors() -> None:
    chain = _chain("iiwa7")
    q = HyperTensor.from_coeffs(torch.rand(3, 2, 7, dtype=torch.float64))
    with pytest.raises(TypeError, match="q must be a HyperTensor"):
        thpk.forward_kinematics(chain, torch.zeros(2, 7, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 7\)"):
        thpk.forward_kinematics(chain, HyperTensor.from_coeffs(torch.rand(3, 2, 6).double()))
    with pytest.raises(TypeError, match="floating point"):
        thpk.forward_kinematics(chain, HyperTensor.from_coeffs(torch.ones(3, 2, 7).cdouble()))
    with pytest.raises(ValueError, match="unknown method 'jet'"):
        thpk.forward_kinematics(chain, q, method="jet")
    with pytest.raises(ValueError, match="frames or frame_names, not both"):
        thpk.forward_kinematics(chain, q, frames="iiwa_link_1", frame_names="iiwa_link_1")
    with pytest.raises(ValueError, match="frame 'nope' is not in the chain"):
        thpk.forward_kinematics(chain, q, frames=["nope"])
    with pytest.raises(TypeError, match="pytorch_kinematics Chain"):
        thpk.forward_kinematics(object(), q)
    assert math.isfinite(float(thpk.forward_kinematics(chain, q)["iiwa_link_ee"].primal.sum()))


def test_joint_values_are_cast_to_the_chain_dtype() -> None:
    # issue 10: a float32 q on a float64 chain is computed in float64 (documented), by both routes
    chain = _chain("iiwa7")
    q32 = torch.rand(3, 2, 7, dtype=torch.float32)
    for method in ("tree", "lift"):
        got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q32), method=method)
        ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q32.double()), method="lift")
        for k in ref:
            assert got[k].dtype == torch.float64
            _assert_close(got[k].coeffs, ref[k].coeffs, f"{method} {k}")


def test_screwchain_from_pk_classmethod() -> None:
    # issue 4 asks for ScrewChain.from_pk; the lead attaches screw_chain_from_pk to ScrewChain
    robot = iiwa7()
    a = torch_hyper.ScrewChain.from_pk(robot.chain)
    b = thpk.screw_chain_from_pk(robot.chain)
    assert torch.equal(a.screws(), b.screws()) and torch.equal(a.home, b.home)
