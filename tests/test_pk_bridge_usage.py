"""torch_hyper.pk used with pytorch-kinematics habits: what pk's FK takes, the bridge takes (or
refuses in one line), and it never answers differently from pk's FK on the same chain.

References: nested ``torch.func.jvp`` through pk's plain ``forward_kinematics_tensor`` along
trajectories with closed-form Taylor coefficients (tests/pk_models.py), and pk's own FK run on
HyperTensors (``method="lift"``); never the tree kernel's own earlier output.
"""

from __future__ import annotations

import gc
import warnings

import pytest
import pytorch_kinematics as pk
import torch
from torch import Tensor

import torch_hyper
import torch_hyper.pk as thpk
from tests._refs import nested_jvp_derivatives
from tests.pk_models import Trajectory, random_tree_urdf
from torch_hyper import HyperTensor
from torch_hyper.pk import _tree

TIMES = torch.tensor([-0.7, 0.2, 0.9], dtype=torch.float64)
RTOL = 1e-10

#: pk's own URDF reader rounds these rpy offsets to float32: moved to float64 their rotations
#: are off orthonormal by ~1e-8 while the axes stay exactly of unit length; j2 is a mimic joint
#: (pk, like torch_hyper's loader, reads it as a joint of its own)
PK_URDF = """<robot name="m">
<link name="base"/><link name="a"/><link name="b"/><link name="c"/>
<joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
  <origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
  <origin xyz="0.2 0 0.1" rpy="0.3 0.2 0.1"/><axis xyz="0 1 0"/>
  <limit lower="-2" upper="2" effort="1" velocity="1"/>
  <mimic joint="j1" multiplier="2" offset="0.1"/></joint>
<joint name="j3" type="fixed"><parent link="b"/><child link="c"/>
  <origin xyz="0.2 0.1 0.1" rpy="0 0 0.5"/></joint>
</robot>"""


def _tree_chain(seed: int = 0) -> pk.Chain:
    return thpk.build_chain_from_urdf(random_tree_urdf(seed))


def _close(got: Tensor, ref: Tensor, what: str, rtol: float = RTOL) -> None:
    scale = max(1.0, float(ref.abs().max()))
    err = float((got - ref).abs().max())
    assert err <= rtol * scale, f"{what}: error {err:.3e} vs scale {scale:.3e}"


def _jvp_ref(chain: pk.Chain, traj, order: int) -> Tensor:
    """(K+1, num_frames, B, 4, 4) derivatives of pk's plain FK along ``traj``."""
    ref = nested_jvp_derivatives(
        lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False), TIMES, order
    )
    return torch.stack(list(ref))


def _check_against(chain: pk.Chain, got: dict[str, HyperTensor], ref: Tensor, what: str) -> None:
    for name, g in got.items():
        i = chain.frame_to_idx[name]
        for j in range(ref.shape[0]):
            _close(g.derivative(j), ref[j][i], f"{what} {name} derivative {j}")


def _lift_ref(chain: pk.Chain, q: HyperTensor) -> dict[str, HyperTensor]:
    return thpk.forward_kinematics(chain, q, method="lift")


# ---------------------------------------------------------------------------------------------
# q as pk takes it
# ---------------------------------------------------------------------------------------------


def test_dict_q_as_pk_takes_it() -> None:
    # pk's Chain.forward_kinematics takes {joint name: value}; the bridge refused it
    chain = _tree_chain()
    names = chain.get_joint_parameter_names()
    traj = Trajectory.random(chain.n_joints, seed=3)
    qc = traj.coeffs(TIMES, 3)
    held = 0.4  # one joint held still, as a plain number (pk takes numbers in its dicts)

    def still(s: Tensor) -> Tensor:
        q = traj(s).clone()
        q[..., 2] = held
        return q

    d: dict[str, object] = {
        n: HyperTensor.from_coeffs(qc[..., i]) for i, n in enumerate(names) if i != 2
    }
    d[names[2]] = held
    d = dict(reversed(list(d.items())))  # any key order: pk maps by name
    ref = _jvp_ref(chain, still, 3)
    for method in ("tree", "lift"):
        got = thpk.forward_kinematics(chain, d, method=method)
        assert list(got) == chain.get_frame_names(exclude_fixed=False)
        _check_against(chain, got, ref, f"dict/{method}")
    stacked = thpk.forward_kinematics_tensor(chain, d)
    for j in range(4):
        _close(stacked.derivative(j), ref[j], f"forward_kinematics_tensor derivative {j}")
    # a 0-d plain tensor broadcasts over the batch, as a number does
    d[names[2]] = torch.tensor(held, dtype=torch.float64)
    _check_against(chain, thpk.forward_kinematics(chain, d), ref, "dict with a 0-d tensor")


def test_dict_q_refusals_name_the_problem() -> None:
    chain = _tree_chain()
    names = chain.get_joint_parameter_names()
    q = {n: HyperTensor.from_coeffs(torch.rand(3, 2, dtype=torch.float64)) for n in names}
    with pytest.raises(ValueError, match=rf"no value for the joints \['{names[-1]}'\]"):
        thpk.forward_kinematics(chain, {n: v for n, v in q.items() if n != names[-1]})
    with pytest.raises(ValueError, match=r"names \['nope'\], which are not joints"):
        thpk.forward_kinematics(chain, {**q, "nope": q[names[0]]})
    with pytest.raises(ValueError, match="different orders"):
        bad = HyperTensor.from_coeffs(torch.rand(5, 2, dtype=torch.float64))
        thpk.forward_kinematics(chain, {**q, names[0]: bad})
    with pytest.raises(TypeError, match="dict of plain values"):
        thpk.forward_kinematics(chain, {n: 0.1 for n in names})
    with pytest.raises(ValueError, match="do not broadcast"):
        bad = HyperTensor.from_coeffs(torch.rand(3, 5, dtype=torch.float64))
        thpk.forward_kinematics(chain, {**q, names[0]: bad})
    with pytest.raises(TypeError, match=r"q\['j0_revolute'\] must be a HyperTensor or a real"):
        thpk.forward_kinematics(chain, {**q, "j0_revolute": "0.1"})
    # a plain tensor or a list: refused in one line naming what it got
    with pytest.raises(TypeError, match="or a dict .* got list"):
        thpk.forward_kinematics(chain, [q[n] for n in names])
    with pytest.raises(TypeError, match="or a dict .* got Tensor"):
        thpk.hyper_states(chain, torch.zeros(2, chain.n_joints, dtype=torch.float64))


# ---------------------------------------------------------------------------------------------
# frames as pk takes them
# ---------------------------------------------------------------------------------------------


def test_frames_by_pk_frame_indices() -> None:
    # pk's habit: chain.forward_kinematics(q, chain.get_frame_indices(...)); the bridge read
    # the indices as names and refused them ("frame tensor(2) is not in the chain")
    chain = _tree_chain()
    traj = Trajectory.random(chain.n_joints, seed=5)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 2))
    ref = _jvp_ref(chain, traj, 2)
    idx = chain.get_frame_indices("tool_b", "link_3")
    with torch_hyper.lift(2):
        pk_keys = list(chain.forward_kinematics(q, idx))
    for frames in (idx, [int(i) for i in idx], [idx[0], "link_3"]):
        got = thpk.forward_kinematics(chain, q, frames)
        assert list(got) == pk_keys == ["tool_b", "link_3"]
        _check_against(chain, got, ref, "by index")
    states = thpk.hyper_states(chain, q, frame_names=idx)  # the keyword spelling there too
    assert list(states) == pk_keys
    for name, st in states.items():
        _close(st.pose, ref[0][chain.frame_to_idx[name]], f"hyper_states {name} pose")
    with pytest.raises(ValueError, match="frame index 10 is out of range for the 10 frames"):
        thpk.forward_kinematics(chain, q, [10])
    with pytest.raises(TypeError, match="integer tensor"):
        thpk.forward_kinematics(chain, q, torch.tensor([1.0]))
    with pytest.raises(TypeError, match="frame names .* got bool"):
        thpk.forward_kinematics(chain, q, [True])


def test_hyper_states_takes_frame_names_and_dicts() -> None:
    chain = _tree_chain()
    names = chain.get_joint_parameter_names()
    traj = Trajectory.random(chain.n_joints, seed=8)
    qc = traj.coeffs(TIMES, 3)
    d = {n: HyperTensor.from_coeffs(qc[..., i]) for i, n in enumerate(names)}
    ref = _lift_ref(chain, HyperTensor.from_coeffs(qc))
    for frames in (["link_4", "tool_a"], "tool_a"):
        got = thpk.hyper_states(chain, d, frame_names=frames)
        assert list(got) == ([frames] if isinstance(frames, str) else frames)
        for name, st in got.items():
            want = torch_hyper.HyperSE3.from_transform(ref[name])
            _close(st.coeffs, want.coeffs, f"hyper_states {name}")
    assert thpk.hyper_states(chain, d, frame_names=[]) == {}
    with pytest.raises(ValueError, match="frames or frame_names, not both"):
        thpk.hyper_states(chain, d, "tool_a", frame_names="tool_a")


# ---------------------------------------------------------------------------------------------
# a chain changed after its kernel was built
# ---------------------------------------------------------------------------------------------


def _edits():
    def offset_no_grad(chain: pk.Chain) -> None:
        with torch.no_grad():
            chain._static_offsets[chain.frame_to_idx["link_5"], 0, 3] += 0.25

    def offset_data(chain: pk.Chain) -> None:  # no version counter sees this one
        chain._static_offsets.data[chain.frame_to_idx["link_6"], :3, 3] *= 1.5

    def axis_numpy(chain: pk.Chain) -> None:  # nor this one
        chain.axes.numpy()[1] = [0.0, 0.6, 0.8]

    return [offset_no_grad, offset_data, axis_numpy]


@pytest.mark.parametrize("edit", _edits(), ids=lambda f: f.__name__)
def test_kernel_follows_in_place_edits_of_the_chain(edit) -> None:
    # the cached kernel returned the old geometry silently after an in-place edit
    chain = _tree_chain()
    traj = Trajectory.random(chain.n_joints, seed=2)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 3))
    thpk.forward_kinematics(chain, q)  # builds and caches the kernel
    edit(chain)
    _check_against(chain, thpk.forward_kinematics(chain, q), _jvp_ref(chain, traj, 3), "edited")


def test_one_frame_screw_route_follows_an_edit() -> None:
    # one frame under reverse mode on >= 1024 samples runs a cached screw chain: rebuilt too
    chain = _tree_chain()
    g = torch.Generator().manual_seed(0)
    qc = torch.randn(3, 1100, chain.n_joints, generator=g, dtype=torch.float64)
    q = HyperTensor.from_coeffs(qc.requires_grad_())
    thpk.forward_kinematics(chain, q, "tool_b")
    with torch.no_grad():
        chain._static_offsets[chain.frame_to_idx["link_7"], 1, 3] -= 0.3
    got = thpk.forward_kinematics(chain, q, "tool_b")["tool_b"].coeffs
    ref = _lift_ref(chain, HyperTensor.from_coeffs(qc.detach()))["tool_b"].coeffs
    _close(got.detach(), ref, "one frame after the edit", 1e-12)


def test_an_edit_that_changes_nothing_keeps_the_kernel() -> None:
    chain = _tree_chain()
    kern = _tree.tree_kernel(chain)
    with torch.no_grad():
        chain._static_offsets.mul_(1.0)  # bumps the version, same values
    assert _tree.tree_kernel(chain) is kern
    chain.to(dtype=torch.float32)
    assert _tree.tree_kernel(chain) is not kern and _tree.tree_kernel(chain).dtype == torch.float32


def test_chains_built_and_dropped_in_a_loop() -> None:
    # a cache keyed on id(chain) would hand a dead chain's kernel to a new one at the same id
    for seed in range(4):
        chain = _tree_chain(seed)
        traj = Trajectory.random(chain.n_joints, seed=seed)
        q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 2))
        _check_against(chain, thpk.forward_kinematics(chain, q), _jvp_ref(chain, traj, 2), "loop")
        del chain
        gc.collect()


def test_kernel_caches_are_bounded_across_chains() -> None:
    # pk's lru_cache on Chain.get_joint_parameter_names keeps up to 128 dropped chains alive;
    # a kernel cached on each (plans, result pools) went with them: now only the chains used
    # most recently keep theirs, and an evicted chain rebuilds it, with the same results
    from torch_hyper.pk import _tree_pool

    chains = [_tree_chain(seed) for seed in range(_tree_pool.KERNELS_MAX + 3)]
    trajs = [Trajectory.random(c.n_joints, seed=i) for i, c in enumerate(chains)]
    first = None
    for c, traj in zip(chains, trajs):
        out = thpk.forward_kinematics(c, HyperTensor.from_coeffs(traj.coeffs(TIMES, 2)))
        first = out if first is None else first
    held = [hasattr(c, _tree._CACHE_ATTR) for c in chains]
    assert (
        sum(held) == _tree_pool.KERNELS_MAX
        and held[-_tree_pool.KERNELS_MAX :] == [True] * _tree_pool.KERNELS_MAX
    )
    assert not held[0]
    again = thpk.forward_kinematics(chains[0], HyperTensor.from_coeffs(trajs[0].coeffs(TIMES, 2)))
    assert hasattr(chains[0], _tree._CACHE_ATTR) and not hasattr(chains[3], _tree._CACHE_ATTR)
    for name, h in first.items():
        assert torch.equal(again[name].coeffs, h.coeffs), name
    _check_against(chains[0], again, _jvp_ref(chains[0], trajs[0], 2), "rebuilt")


def test_differentiated_geometry_takes_pks_route() -> None:
    # calibration: gradients w.r.t. pk's offsets. The kernel holds the geometry as constants,
    # so it lost them (None, or "does not require grad" when q is a constant)
    chain = _tree_chain()
    traj = Trajectory.random(chain.n_joints, seed=4)
    qc = traj.coeffs(TIMES, 3).requires_grad_()
    chain._static_offsets.requires_grad_(True)
    grads = {}
    for method in ("tree", "lift"):
        chain._static_offsets.grad, qc.grad = None, None
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method=method)
        if method == "tree":
            assert any("_static_offsets are differentiated" in str(w.message) for w in seen)
        sum(o.coeffs[3].pow(2).sum() for o in out.values()).backward()
        assert chain._static_offsets.grad is not None and qc.grad is not None
        grads[method] = (chain._static_offsets.grad.clone(), qc.grad.clone())
    for a, b in zip(grads["tree"], grads["lift"]):
        _close(a, b, "gradient")


# ---------------------------------------------------------------------------------------------
# chains loaded by pk itself
# ---------------------------------------------------------------------------------------------


def test_pk_loaded_chain_matches_pks_own_fk() -> None:
    # pk.build_chain_from_urdf(...).to(float64): offsets rounded to float32 are not rotations
    # to float64 rounding; Theorem 2 then differed from pk's FK by ~1e-7 in every derivative
    chain = pk.build_chain_from_urdf(PK_URDF).to(dtype=torch.float64)
    assert chain.get_joint_parameter_names() == ["j1", "j2"]  # the mimic joint is a joint
    traj = Trajectory.random(2, seed=1)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 3))
    ref = _jvp_ref(chain, traj, 3)
    with pytest.warns(UserWarning, match="joint of frame 'a' is not a rotation to torch.float64"):
        got = thpk.forward_kinematics(chain, q)
    _check_against(chain, got, ref, "pk-loaded")
    with pytest.warns(UserWarning, match="frame 'a' of this chain is not rigid"):
        thpk.screw_chain_from_pk(chain)
    # torch_hyper's loader: exact geometry, the tree kernel, no warning
    exact = thpk.build_chain_from_urdf(PK_URDF)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = thpk.forward_kinematics(exact, q)
        screw = thpk.screw_chain_from_pk(exact)
    _check_against(exact, got, _jvp_ref(exact, traj, 3), "exact loader")
    _close(screw.hyper_transform_coeffs(q.coeffs), got["c"].coeffs, "screw chain")


def test_a_chain_the_kernel_refuses_is_not_rebuilt_every_call(monkeypatch) -> None:
    """The refusal is cached with the chain's key: later calls fall back (and warn) without
    building the kernel again; a chain mended in place (exact offsets) gets the kernel."""
    chain = pk.build_chain_from_urdf(PK_URDF).to(dtype=torch.float64)
    builds = []
    real = _tree.TreeKernel.__init__

    def counting(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        builds.append(1)
        real(self, *a, **k)

    monkeypatch.setattr(_tree.TreeKernel, "__init__", counting)
    traj = Trajectory.random(2, seed=2)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 2))
    with pytest.warns(UserWarning, match="not a rotation"):
        for _ in range(3):
            thpk.forward_kinematics(chain, q)
    assert len(builds) == 1
    exact = thpk.build_chain_from_urdf(PK_URDF)
    with torch.no_grad():
        chain._static_offsets.copy_(exact._static_offsets)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = thpk.forward_kinematics(chain, q)
    assert len(builds) == 2
    _check_against(chain, got, _jvp_ref(chain, traj, 2), "mended chain")


# ---------------------------------------------------------------------------------------------
# other habits
# ---------------------------------------------------------------------------------------------


def test_bridge_inside_a_lift_block() -> None:
    # inside `with lift(K):` (where pk's own calls work) the tree kernel built its constants
    # as HyperTensors and failed (torch.equal has no hypercomplex rule)
    chain = _tree_chain()
    traj = Trajectory.random(chain.n_joints, seed=6)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 3))
    names = chain.get_joint_parameter_names()
    with torch_hyper.lift(3):
        got = thpk.forward_kinematics(chain, q)
        by_dict = thpk.forward_kinematics(chain, {n: q[..., i] for i, n in enumerate(names)})
        states = thpk.hyper_states(chain, q, "tool_b")
    ref = _jvp_ref(chain, traj, 3)
    _check_against(chain, got, ref, "under lift")
    _check_against(chain, by_dict, ref, "dict under lift")
    assert type(states["tool_b"].pose) is Tensor


@pytest.mark.parametrize(("end", "root"), [("tool_b", "link_5"), ("tool_a", "link_2")])
def test_serial_chain_from_an_inner_root(end: str, root: str) -> None:
    # pk.SerialChain(chain, end, root): poses relative to the root frame, as pk gives them
    serial = pk.SerialChain(_tree_chain(), end, root, dtype=torch.float64)
    traj = Trajectory.random(serial.n_joints, seed=9)
    q = HyperTensor.from_coeffs(traj.coeffs(TIMES, 3))
    ref = _jvp_ref(serial, traj, 3)
    _check_against(serial, thpk.forward_kinematics(serial, q), ref, f"{root}->{end}")
    screw = thpk.screw_chain_from_pk(serial)
    for j in range(4):
        got = HyperTensor.from_coeffs(screw.hyper_transform_coeffs(q.coeffs)).derivative(j)
        _close(got, ref[j][serial.frame_to_idx[end]], f"screw {root}->{end} derivative {j}")
