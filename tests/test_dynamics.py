"""Hyper inverse dynamics (torch_hyper.dynamics) against Pinocchio, closed forms, nested autograd.

References, none of them torch_hyper's own arithmetic:

* Pinocchio's ``rnea``, ``crba`` and ``computeRNEADerivatives`` (tau, M, and tau' by the chain
  rule ``dtau/dq q' + dtau/dv q'' + M q'''``);
* a plain-torch spatial-algebra RNEA written below (Featherstone's 6-vectors, accelerations
  propagated explicitly), differentiated along a polynomial trajectory by nested autograd;
* the textbook closed form of the 2-link planar arm, also evaluated in hyper arithmetic;
* central finite differences (gradients of the penalties).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

import torch_hyper as th
from torch_hyper import dynamics as D
from torch_hyper.dynamics import _rnea
from torch_hyper.robots import iiwa7

from ._pin import PinModel
from ._refs import nested_derivatives, skew

IIWA = str(iiwa7().urdf_path)


# ------------------------------------------------------------------------- test models
def _rand_inertia(rng: np.random.Generator) -> np.ndarray:
    """A physically valid, full (non-diagonal) inertia tensor: random point masses."""
    pts = rng.normal(scale=0.08, size=(5, 3))
    ms = rng.uniform(0.1, 1.0, 5)
    return sum(m * (p @ p * np.eye(3) - np.outer(p, p)) for m, p in zip(ms, pts))


def random_tree(seed: int = 0) -> dict:
    """Python description of a branched tree with random parameters.

    Joints (parent link -> child link): j1 rev base->a, j2 rev a->b, j3 prismatic b->c,
    fix (fixed) b->b2 (its inertia merges into b), j4 continuous a->d (a branch; d has no
    inertial: a massless intermediate link), j5 rev d->e.
    """
    rng = np.random.default_rng(seed)
    links = ["base", "a", "b", "c", "b2", "d", "e"]
    joints = [
        ("j1", "revolute", "base", "a"),
        ("j2", "revolute", "a", "b"),
        ("j3", "prismatic", "b", "c"),
        ("fix", "fixed", "b", "b2"),
        ("j4", "continuous", "a", "d"),
        ("j5", "revolute", "d", "e"),
    ]
    inertial = {}
    for ln in links:
        if ln == "d":
            continue
        inertial[ln] = {
            "mass": float(rng.uniform(0.5, 3.0)),
            "xyz": rng.normal(scale=0.1, size=3),
            "rpy": rng.uniform(-math.pi, math.pi, 3),
            "I": _rand_inertia(rng),
        }
    jdata = []
    for name, typ, parent, child in joints:
        jdata.append(
            {
                "name": name,
                "type": typ,
                "parent": parent,
                "child": child,
                "xyz": rng.normal(scale=0.3, size=3),
                "rpy": rng.uniform(-math.pi, math.pi, 3),
                "axis": rng.normal(size=3) * 2.0,  # not unit: the parser normalises
            }
        )
    return {"links": links, "joints": jdata, "inertial": inertial}


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in x)


def tree_urdf(desc: dict, declaration: bool = True) -> str:
    out = ['<?xml version="1.0" encoding="utf-8"?>'] if declaration else []
    out.append('<robot name="random_tree">')
    for ln in desc["links"]:
        ine = desc["inertial"].get(ln)
        if ine is None:
            out.append(f'<link name="{ln}"/>')
            continue
        i = ine["I"]
        out.append(
            f'<link name="{ln}"><inertial><origin xyz="{_v(ine["xyz"])}" rpy="{_v(ine["rpy"])}"/>'
            f'<mass value="{float(ine["mass"])!r}"/><inertia ixx="{float(i[0, 0])!r}" '
            f'ixy="{float(i[0, 1])!r}" ixz="{float(i[0, 2])!r}" iyy="{float(i[1, 1])!r}" '
            f'iyz="{float(i[1, 2])!r}" izz="{float(i[2, 2])!r}"/>'
            "</inertial></link>"
        )
    for j in desc["joints"]:
        axis = "" if j["type"] == "fixed" else f'<axis xyz="{_v(j["axis"])}"/>'
        out.append(
            f'<joint name="{j["name"]}" type="{j["type"]}"><parent link="{j["parent"]}"/>'
            f'<child link="{j["child"]}"/><origin xyz="{_v(j["xyz"])}" rpy="{_v(j["rpy"])}"/>'
            f'{axis}<limit lower="-3" upper="3" effort="10" velocity="5"/></joint>'
        )
    out.append("</robot>")
    return "\n".join(out)


def planar_urdf(m1, m2, l1, lc1, lc2, i1, i2) -> str:
    return f"""<robot name="planar2">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="{lc1} 0 0"/><mass value="{m1}"/>
    <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="{i1}"/></inertial></link>
  <link name="l2"><inertial><origin xyz="{lc2} 0 0"/><mass value="{m2}"/>
    <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{i2}"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="{l1} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""


def _states(rng, b, n):
    return [rng.normal(size=(b, n)) for _ in range(4)]


def _hyper(q, v, a, j, dtype=torch.float64):
    """HyperTensor of order 3 from derivatives q, q', q'', q''' (b, n)."""
    return th.HyperTensor.from_derivatives(torch.tensor(np.stack([q, v, a, j]), dtype=dtype))


# ---------------------------------------------------------------------------- pinocchio
@pytest.mark.parametrize("which", ["iiwa7", "random_tree"])
def test_tau_and_rate_match_pinocchio(which):
    if which == "iiwa7":
        model = D.from_urdf(IIWA)
        ref = PinModel(IIWA, model.joint_names, from_file=True)
    else:
        text = tree_urdf(random_tree(1))
        model = D.from_urdf(text)
        ref = PinModel(text, model.joint_names)
    rng = np.random.default_rng(2)
    q, v, a, j = _states(rng, 6, model.dof)
    plain = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a)))
    hyper = model.inverse_dynamics(_hyper(q, v, a, j))
    assert isinstance(hyper, th.HyperTensor) and hyper.order == 1
    for b in range(6):
        tau_ref = ref.rnea(q[b], v[b], a[b])
        scale = 1.0 + np.abs(tau_ref).max()
        np.testing.assert_allclose(plain[b].numpy(), tau_ref, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(hyper.derivative(0)[b].numpy(), tau_ref, atol=1e-12 * scale)
        rate_ref = ref.rate(q[b], v[b], a[b], j[b])
        np.testing.assert_allclose(
            hyper.derivative(1)[b].numpy(), rate_ref, atol=1e-11 * (1 + np.abs(rate_ref).max())
        )


def test_order_two_gives_plain_torques():
    model = D.from_urdf(IIWA)
    ref = PinModel(IIWA, model.joint_names, from_file=True)
    rng = np.random.default_rng(3)
    q, v, a, _ = _states(rng, 3, 7)
    tau = model.inverse_dynamics(th.HyperTensor.from_derivatives(torch.tensor(np.stack([q, v, a]))))
    assert not isinstance(tau, th.HyperTensor) and tau.shape == (3, 7)
    for b in range(3):
        np.testing.assert_allclose(tau[b].numpy(), ref.rnea(q[b], v[b], a[b]), atol=1e-12)


def test_mass_matrix_and_armature_match_pinocchio():
    text = tree_urdf(random_tree(4))
    arm = [0.1, 0.2, 0.3, 0.4, 0.5]
    model = D.from_urdf(text, armature=arm)
    ref = PinModel(text, model.joint_names)
    ref.model.armature = np.array(arm)[np.argsort(ref.vidx)]
    rng = np.random.default_rng(5)
    q, v, a, _ = _states(rng, 4, 5)
    mm = model.mass_matrix(torch.tensor(q))
    tau = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a)))
    for b in range(4):
        np.testing.assert_allclose(mm[b].numpy(), ref.mass(q[b]), atol=1e-13)
        np.testing.assert_allclose(tau[b].numpy(), ref.rnea(q[b], v[b], a[b]), atol=1e-12)


def test_batch_shapes_and_chunks_match_pinocchio(monkeypatch):
    monkeypatch.setattr(_rnea, "CHUNK", 4)  # several chunks, the last one partial
    model = D.from_urdf(IIWA)
    ref = PinModel(IIWA, model.joint_names, from_file=True)
    rng = np.random.default_rng(6)
    q, v, a, j = (x.reshape(3, 3, 7) for x in _states(rng, 9, 7))
    out = model.inverse_dynamics(_hyper(q, v, a, j))
    assert out.shape == (3, 3, 7)
    for b in np.ndindex(3, 3):
        np.testing.assert_allclose(
            out.derivative(0)[b].numpy(), ref.rnea(q[b], v[b], a[b]), atol=1e-11
        )
        np.testing.assert_allclose(
            out.derivative(1)[b].numpy(), ref.rate(q[b], v[b], a[b], j[b]), atol=1e-10
        )


def test_float32():
    model = D.from_urdf(IIWA, dtype=torch.float32)
    ref = PinModel(IIWA, model.joint_names, from_file=True)
    rng = np.random.default_rng(7)
    q, v, a, j = _states(rng, 4, 7)
    out = model.inverse_dynamics(_hyper(q, v, a, j, dtype=torch.float32))
    assert out.dtype == torch.float32
    for b in range(4):
        tau_ref, rate_ref = ref.rnea(q[b], v[b], a[b]), ref.rate(q[b], v[b], a[b], j[b])
        np.testing.assert_allclose(
            out.derivative(0)[b].numpy(), tau_ref, rtol=1e-4, atol=1e-4 * np.abs(tau_ref).max()
        )
        np.testing.assert_allclose(
            out.derivative(1)[b].numpy(), rate_ref, rtol=1e-4, atol=1e-4 * np.abs(rate_ref).max()
        )


# ------------------------------------------------------------------ joint order (vs pk)
@pytest.mark.parametrize("which", ["iiwa7", "random_tree"])
def test_joint_names_follow_pk(which):
    import pytorch_kinematics as pk

    text = open(IIWA).read() if which == "iiwa7" else tree_urdf(random_tree(0), declaration=False)
    model = D.from_urdf(text)
    assert list(model.joint_names) == pk.build_chain_from_urdf(text).get_joint_parameter_names()


def test_input_forms_agree(tmp_path):
    desc = random_tree(8)
    text = tree_urdf(desc)
    path = tmp_path / "tree.urdf"
    path.write_text(text)
    q = torch.randn(2, 5, dtype=torch.float64)
    ref = D.from_urdf(tree_urdf(desc, declaration=False)).inverse_dynamics(q, q, q)
    for data in (text, text.encode(), path, str(path)):
        np.testing.assert_array_equal(D.from_urdf(data).inverse_dynamics(q, q, q).numpy(), ref)


# ---------------------------------------------- tau'' (and tau''') vs nested autograd
def _rot(axis, angle):
    """Rodrigues rotation (torch) about a unit axis by a (possibly differentiable) angle."""
    k = torch.tensor(
        [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]],
        dtype=torch.float64,
    )
    return (
        torch.eye(3, dtype=torch.float64) + torch.sin(angle) * k + (1 - torch.cos(angle)) * (k @ k)
    )


def _rpy_np(rpy):
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _sx(v):
    """Spatial motion cross-product matrix of v = (w, v_lin) (6x6), Featherstone's crm."""
    w, u = v[:3], v[3:]
    top = torch.cat([skew(w), torch.zeros(3, 3, dtype=torch.float64)], 1)
    bot = torch.cat([skew(u), skew(w)], 1)
    return torch.cat([top, bot], 0)


def plain_spatial_rnea(desc, names, q, qd, qdd, gravity=(0.0, 0.0, -9.81)):
    """Featherstone's RNEA with 6x6 spatial transforms, written from the tree description.

    Joints without a fixed joint in between (the tree's fixed joint 'fix' is handled by
    attaching link b2's spatial inertia to b via the 6x6 transform). Returns tau (n,).
    """
    f64 = torch.float64
    byname = {j["name"]: j for j in desc["joints"]}
    body_of_child = {}
    for k, n in enumerate(names):
        body_of_child[byname[n]["child"]] = k

    def spatial_inertia(ine):
        rc = _rpy_np(ine["rpy"])
        ic = rc @ ine["I"] @ rc.T
        c = np.asarray(ine["xyz"])
        cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
        m = ine["mass"]
        top = np.hstack([ic + m * cx @ cx.T, m * cx])
        bot = np.hstack([m * cx.T, m * np.eye(3)])
        return torch.tensor(np.vstack([top, bot]), dtype=f64)

    def xform(rot, pos):
        """Plücker transform from parent to child coordinates, child frame (rot, pos) in parent."""
        e = rot.T
        z = torch.zeros(3, 3, dtype=f64)
        return torch.cat([torch.cat([e, z], 1), torch.cat([-e @ skew(pos), e], 1)], 0)

    inertias = []
    parents = []
    for n in names:
        j = byname[n]
        ine = desc["inertial"].get(j["child"])
        inertias.append(spatial_inertia(ine) if ine else torch.zeros(6, 6, dtype=f64))
        parents.append(body_of_child.get(j["parent"], -1))
    for j in desc["joints"]:
        if j["type"] == "fixed":  # attach the child link's inertia to the parent body
            b = body_of_child[j["parent"]]
            x = xform(torch.tensor(_rpy_np(j["rpy"]), dtype=f64), torch.tensor(j["xyz"]))
            inertias[b] = inertias[b] + x.T @ spatial_inertia(desc["inertial"][j["child"]]) @ x
    vs, accs, fs, xs, ss = [], [], [], [], []
    a_grav = torch.tensor([0, 0, 0, *(-g for g in gravity)], dtype=f64)
    for k, n in enumerate(names):
        j = byname[n]
        axis = np.asarray(j["axis"]) / np.linalg.norm(j["axis"])
        rt = torch.tensor(_rpy_np(j["rpy"]), dtype=f64)
        pt = torch.tensor(j["xyz"], dtype=f64)
        if j["type"] == "prismatic":
            rot, pos = rt, pt + rt @ torch.tensor(axis, dtype=f64) * q[k]
            s = torch.tensor([0, 0, 0, *axis], dtype=f64)
        else:
            rot, pos = rt @ _rot(axis, q[k]), pt
            s = torch.tensor([*axis, 0, 0, 0], dtype=f64)
        x = xform(rot, pos)
        p = parents[k]
        v_p = vs[p] if p >= 0 else torch.zeros(6, dtype=f64)
        a_p = accs[p] if p >= 0 else a_grav
        v = x @ v_p + s * qd[k]
        acc = x @ a_p + s * qdd[k] + _sx(v) @ (s * qd[k])
        f = inertias[k] @ acc - _sx(v).T @ (inertias[k] @ v)  # crf(v) = -crm(v)^T
        vs.append(v)
        accs.append(acc)
        fs.append(f)
        xs.append(x)
        ss.append(s)
    tau = [None] * len(names)
    for k in range(len(names) - 1, -1, -1):
        tau[k] = ss[k] @ fs[k]
        if parents[k] >= 0:
            fs[parents[k]] = fs[parents[k]] + xs[k].T @ fs[k]
    return torch.stack(tau)


@pytest.mark.parametrize("order", [4, 5])
def test_higher_torque_derivatives_match_nested_autograd(order):
    desc = random_tree(9)
    model = D.from_urdf(tree_urdf(desc))
    n = model.dof
    rng = np.random.default_rng(10)
    c = torch.tensor(rng.normal(scale=0.7, size=(order + 1, n)))  # q(t) = sum_j c_j t^j

    def traj(t, d):  # d-th derivative of the polynomial
        out = torch.zeros(n, dtype=torch.float64) + 0 * t
        for jj in range(d, order + 1):
            out = out + c[jj] * (math.factorial(jj) / math.factorial(jj - d)) * t ** (jj - d)
        return out

    def tau_of_t(t):
        return plain_spatial_rnea(desc, model.joint_names, traj(t, 0), traj(t, 1), traj(t, 2))

    t0 = 0.3
    ref = nested_derivatives(tau_of_t, t0, order - 2)
    # Taylor coefficients of q at t0: the j-th derivative over j!
    derivs = torch.stack([traj(torch.tensor(t0, dtype=torch.float64), d) for d in range(order + 1)])
    hyper = model.inverse_dynamics(th.HyperTensor.from_derivatives(derivs.detach()))
    assert hyper.order == order - 2
    for jj in range(order - 1):
        np.testing.assert_allclose(
            hyper.derivative(jj).numpy(),
            ref[jj].numpy(),
            rtol=1e-10,
            atol=1e-10 * ref[jj].abs().max().item(),
        )


# --------------------------------------------------------------- 2-link planar closed form
P = {"m1": 1.7, "m2": 1.1, "l1": 0.6, "lc1": 0.25, "lc2": 0.3, "i1": 0.05, "i2": 0.04}
G = 9.81


def planar_closed_form(q1, q2, qd1, qd2, qdd1, qdd2, g=G):
    """tau of the planar arm (gravity along -y), works on plain and hyper scalars."""
    m1, m2, l1, lc1, lc2, i1, i2 = (P[k] for k in ("m1", "m2", "l1", "lc1", "lc2", "i1", "i2"))
    c2, s2 = torch.cos(q2), torch.sin(q2)
    m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
    m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
    m22 = m2 * lc2**2 + i2
    h = m2 * l1 * lc2 * s2
    g1 = (m1 * lc1 + m2 * l1) * g * torch.cos(q1) + m2 * lc2 * g * torch.cos(q1 + q2)
    g2 = m2 * lc2 * g * torch.cos(q1 + q2)
    tau1 = m11 * qdd1 + m12 * qdd2 - h * (2 * qd1 * qd2 + qd2 * qd2) + g1
    tau2 = m12 * qdd1 + m22 * qdd2 + h * qd1 * qd1 + g2
    return tau1, tau2


def _planar_model(**kw):
    return D.from_urdf(planar_urdf(**P), gravity=(0.0, -G, 0.0), **kw)


def test_planar_gravity_only_and_zero_velocity_closed_form():
    model = _planar_model()
    q = torch.tensor([[0.3, -1.1], [2.0, 0.7], [-0.4, 2.9]], dtype=torch.float64)
    z = torch.zeros_like(q)
    qdd = torch.tensor([[1.5, -0.5], [0.0, 2.0], [-3.0, 1.0]], dtype=torch.float64)
    grav = model.gravity_torques(q)
    ref_g = torch.stack(planar_closed_form(q[:, 0], q[:, 1], *z.T, *z.T), -1)
    torch.testing.assert_close(grav, ref_g, rtol=1e-13, atol=1e-13)
    tau = model.inverse_dynamics(q, z, qdd)
    ref = torch.stack(planar_closed_form(q[:, 0], q[:, 1], *z.T, qdd[:, 0], qdd[:, 1]), -1)
    torch.testing.assert_close(tau, ref, rtol=1e-13, atol=1e-13)
    # the mass matrix from the same closed form (tau(e_j) at rest, no gravity)
    mm = model.mass_matrix(q)
    for j in range(2):
        e = torch.zeros_like(q)
        e[:, j] = 1.0
        col = torch.stack(planar_closed_form(q[:, 0], q[:, 1], *z.T, *e.T, g=0.0), -1)
        torch.testing.assert_close(mm[..., j], col, rtol=1e-13, atol=1e-13)


def test_planar_hyper_series_match_closed_form_in_hyper_arithmetic():
    model = _planar_model()
    rng = np.random.default_rng(11)
    order = 5
    q = th.HyperTensor(torch.tensor(rng.normal(size=(order + 1, 4, 2))))
    tau = model.inverse_dynamics(q)
    # closed form evaluated on the hyper joint series: qd = D(q), qdd = D(qd)
    qd = th.HyperTensor(th._series.derivative_series(q.coeffs))
    qdd = th.HyperTensor(th._series.derivative_series(qd.coeffs))
    qt = q.truncate(order - 2)
    qdt = qd.truncate(order - 2)
    t1, t2 = planar_closed_form(
        qt[..., 0], qt[..., 1], qdt[..., 0], qdt[..., 1], qdd[..., 0], qdd[..., 1]
    )
    torch.testing.assert_close(tau.coeffs[..., 0], t1.coeffs, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(tau.coeffs[..., 1], t2.coeffs, rtol=1e-12, atol=1e-12)


def test_damping_and_armature_terms():
    text = planar_urdf(**P).replace(
        '<axis xyz="0 0 1"/><limit', '<axis xyz="0 0 1"/><dynamics damping="0.7"/><limit', 1
    )
    model = D.from_urdf(text, gravity=(0.0, -G, 0.0), damping=True, armature=[0.2, 0.3])
    q, qd, qdd = (torch.tensor([0.3, -0.4], dtype=torch.float64) * k for k in (1, 2, 3))
    tau = model.inverse_dynamics(q, qd, qdd)
    ref = torch.stack(planar_closed_form(*q, *qd, *qdd), -1)
    ref = ref + torch.tensor([0.7, 0.0]) * qd + torch.tensor([0.2, 0.3]) * qdd
    torch.testing.assert_close(tau, ref, rtol=1e-13, atol=1e-13)
    assert model.damping.tolist() == [0.7, 0.0]
    # damping is off by default (rigid-body torques, as Pinocchio's rnea)
    torch.testing.assert_close(
        D.from_urdf(text, gravity=(0.0, -G, 0.0)).inverse_dynamics(q, qd, qdd),
        torch.stack(planar_closed_form(*q, *qd, *qdd), -1),
    )


# ------------------------------------------------------------------ losses and gradients
def _spline_loss(cp, model, loss):
    traj = th.trajectory.BSpline(cp, degree=5, duration=2.0)
    times = torch.linspace(0.0, 2.0, 9, dtype=torch.float64)
    tau = model.inverse_dynamics(traj.sample(times, 3))
    return loss(tau, times)


@pytest.mark.parametrize(
    "loss",
    [
        lambda tau, t: D.torque_rate_penalty(tau),
        lambda tau, t: D.torque_rate_penalty(
            tau, weights=torch.arange(1.0, 8.0), reduction="simpson", times=t
        ),
        lambda tau, t: D.torque_rate_limit_penalty(
            tau, torch.full((7,), 2.0), reduction="trapezoid", dt=0.25
        ),
        lambda tau, t: D.torque_limit_penalty(tau, torch.tensor([5.0, 5, 3, 3, 1, 0.5, 0.2])),
    ],
    ids=["rate", "rate-simpson", "rate-limit", "tau-limit"],
)
def test_penalty_gradients_match_central_differences(loss):
    model = D.from_urdf(IIWA)
    gen = torch.Generator().manual_seed(12)
    cp = (0.5 * torch.randn(8, 7, generator=gen, dtype=torch.float64)).requires_grad_(True)
    val = _spline_loss(cp, model, loss)
    assert val.item() > 0  # the hinges are active for these limits
    (grad,) = torch.autograd.grad(val, cp)
    h = 1e-6
    for _ in range(3):
        d = torch.randn(8, 7, generator=gen, dtype=torch.float64)
        with torch.no_grad():
            fd = (_spline_loss(cp + h * d, model, loss) - _spline_loss(cp - h * d, model, loss)) / (
                2 * h
            )
        np.testing.assert_allclose((grad * d).sum().item(), fd.item(), rtol=1e-6, atol=1e-9)


def test_torque_rate_penalty_value():
    model = D.from_urdf(IIWA)
    rng = np.random.default_rng(13)
    q, v, a, j = _states(rng, 5, 7)
    tau = model.inverse_dynamics(_hyper(q, v, a, j))
    ref = PinModel(IIWA, model.joint_names, from_file=True)
    rates = np.stack([ref.rate(q[b], v[b], a[b], j[b]) for b in range(5)])
    w = np.linspace(0.5, 2.0, 7)
    got = D.torque_rate_penalty(tau, weights=torch.tensor(w)).item()
    np.testing.assert_allclose(got, (rates**2 * w).sum(-1).mean(), rtol=1e-12)
    lim = np.abs(rates).mean(0)
    got = D.torque_rate_limit_penalty(tau, torch.tensor(lim)).item()
    np.testing.assert_allclose(
        got, (np.maximum(np.abs(rates) / lim - 1, 0) ** 2).sum(-1).mean(), rtol=1e-12
    )


def test_torque_profile_matches_pinocchio():
    model = D.from_urdf(IIWA)
    ref = PinModel(IIWA, model.joint_names, from_file=True)
    rng = np.random.default_rng(14)
    q, v, a, j = (x.reshape(2, 6, 7) for x in _states(rng, 12, 7))
    prof = D.torque_profile(model, _hyper(q, v, a, j), time_dim=1)
    assert prof.joint_names == model.joint_names and prof.tau_peak.shape == (2, 7)
    tau = np.array([[ref.rnea(q[i, s], v[i, s], a[i, s]) for s in range(6)] for i in range(2)])
    rate = np.array(
        [[ref.rate(q[i, s], v[i, s], a[i, s], j[i, s]) for s in range(6)] for i in range(2)]
    )
    np.testing.assert_allclose(prof.tau_peak.numpy(), np.abs(tau).max(1), atol=1e-11)
    np.testing.assert_allclose(prof.tau_rms.numpy(), np.sqrt((tau**2).mean(1)), atol=1e-11)
    np.testing.assert_allclose(prof.rate_peak.numpy(), np.abs(rate).max(1), atol=1e-10)
    np.testing.assert_allclose(prof.rate_rms.numpy(), np.sqrt((rate**2).mean(1)), atol=1e-10)


# ----------------------------------------------------------------------------- bad input
def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    return msg


def test_link_without_inertia_is_a_clear_error():
    bare = re.sub(r"<inertial>\s*<origin.*?</inertial>", "", open(IIWA).read(), flags=re.S)
    with pytest.raises(ValueError) as e:
        D.from_urdf(bare)
    msg = _one_line(e)
    assert "iiwa_joint_1" in msg and "<inertial>" in msg
    # only the last link bare: the last joint's torque would be meaningless
    last = re.sub(
        r'(<link name="iiwa_link_7">)\s*<inertial>.*?</inertial>',
        r"\1",
        open(IIWA).read(),
        flags=re.S,
    )
    with pytest.raises(ValueError, match="'iiwa_joint_7' moves no link with an <inertial>"):
        D.from_urdf(last)


def test_order_below_two_is_a_clear_error():
    model = D.from_urdf(IIWA)
    q = th.variable(torch.zeros(7, dtype=torch.float64), 1)
    with pytest.raises(ValueError) as e:
        model.inverse_dynamics(q)
    assert "order 1" in _one_line(e) and "K >= 2" in str(e.value)
    with pytest.raises(ValueError, match="order 1"):
        model.inverse_dynamics_coeffs(torch.zeros(2, 7, dtype=torch.float64))


def test_wrong_joint_count_is_a_clear_error():
    model = D.from_urdf(IIWA)
    with pytest.raises(ValueError) as e:
        model.inverse_dynamics(th.HyperTensor(torch.zeros(4, 3, 6, dtype=torch.float64)))
    msg = _one_line(e)
    assert "6 joint values" in msg and "7 joints" in msg and "iiwa_joint_1" in msg
    z = torch.zeros(7, dtype=torch.float64)
    with pytest.raises(ValueError, match="qdd has 6 joint values"):
        model.inverse_dynamics(z, z, z[:6])


def test_other_bad_input():
    model = D.from_urdf(IIWA)
    q = th.HyperTensor(torch.zeros(4, 7, dtype=torch.float64))
    with pytest.raises(TypeError, match="dtype torch.float32"):
        model.inverse_dynamics(th.HyperTensor(torch.zeros(4, 7, dtype=torch.float32)))
    with pytest.raises(TypeError, match="do not pass qd"):
        model.inverse_dynamics(q, q.primal, q.primal)
    with pytest.raises(TypeError, match="need inverse_dynamics"):
        model.inverse_dynamics(q.primal)
    with pytest.raises(TypeError, match="HyperTensor"):
        D.torque_rate_penalty(q.primal)
    tau2 = model.inverse_dynamics(th.HyperTensor(torch.zeros(3, 7, dtype=torch.float64)))
    with pytest.raises(TypeError, match="HyperTensor"):
        D.torque_rate_penalty(tau2)
    with pytest.raises(ValueError, match="positive"):
        D.torque_rate_limit_penalty(model.inverse_dynamics(q), 0.0)
    text = tree_urdf(random_tree(0))
    for old, new, match in [
        ('type="prismatic"', 'type="floating"', "type 'floating'"),
        ('<axis xyz="', '<axis xzy="', "an <axis> without xyz"),
        ("<mass value=", "<mass valu=", "no <mass"),
        ('<robot name="random_tree">', "<robt>", "not well-formed"),
    ]:
        with pytest.raises(ValueError, match=match):
            D.from_urdf(text.replace(old, new, 1))
    with pytest.raises(ValueError, match="negative"):
        D.from_urdf(re.sub(r'<mass value="', '<mass value="-', text, count=1))


def test_hyper_mass_matrix_matches_nested_autograd():
    desc = random_tree(15)
    model = D.from_urdf(tree_urdf(desc), armature=0.25)
    n, order = model.dof, 3
    rng = np.random.default_rng(16)
    c = torch.tensor(rng.normal(scale=0.7, size=(order + 1, n)))  # q(t) = sum_j c_j t^j
    zero = torch.zeros(n, dtype=torch.float64)

    def mass_of_t(t):
        q = sum(c[j] * t**j for j in range(order + 1))
        cols = [
            plain_spatial_rnea(desc, model.joint_names, q, zero, torch.eye(n)[k], (0, 0, 0))
            for k in range(n)
        ]
        return torch.stack(cols, -1) + 0.25 * torch.eye(n)

    ref = nested_derivatives(mass_of_t, 0.0, order)
    hyper = model.mass_matrix(th.HyperTensor(c))
    assert isinstance(hyper, th.HyperTensor) and hyper.shape == (n, n) and hyper.order == order
    for j in range(order + 1):
        np.testing.assert_allclose(
            hyper.derivative(j).numpy(), ref[j].numpy(), atol=1e-11 * ref[j].abs().max().item()
        )


def test_payload_matches_pinocchio_with_the_payload_in_the_urdf():
    ine = _rand_inertia(np.random.default_rng(17)).tolist()  # Python floats for the XML
    com = (0.01, -0.02, 0.05)
    model = D.from_urdf(IIWA).with_payload("iiwa_link_ee", 1.5, com, ine)
    extra = (
        f'<link name="payload"><inertial><origin xyz="{_v(com)}"/><mass value="1.5"/>'
        f'<inertia ixx="{ine[0][0]!r}" ixy="{ine[0][1]!r}" ixz="{ine[0][2]!r}" '
        f'iyy="{ine[1][1]!r}" iyz="{ine[1][2]!r}" izz="{ine[2][2]!r}"/></inertial></link>'
        '<joint name="tool" type="fixed"><parent link="iiwa_link_ee"/><child link="payload"/>'
        "</joint></robot>"
    )
    text = open(IIWA).read().replace("</robot>", extra)
    ref = PinModel(text, model.joint_names)
    rng = np.random.default_rng(18)
    q, v, a, j = _states(rng, 3, 7)
    out = model.inverse_dynamics(_hyper(q, v, a, j))
    for b in range(3):
        np.testing.assert_allclose(
            out.derivative(0)[b].numpy(), ref.rnea(q[b], v[b], a[b]), atol=1e-11
        )
        np.testing.assert_allclose(
            out.derivative(1)[b].numpy(), ref.rate(q[b], v[b], a[b], j[b]), atol=1e-10
        )
    base = D.from_urdf(IIWA)
    assert not torch.equal(base.masses, model.masses)  # the original model is unchanged
    with pytest.raises(ValueError, match="unknown link 'nope'"):
        base.with_payload("nope", 1.0)
    with pytest.raises(ValueError, match="fixed to the base"):
        base.with_payload("iiwa_link_0", 1.0)


# ------------------------------------------- the hand-written backward (dynamics/_cauchy.py)
def _force_fast_path(monkeypatch, chunk):
    """Route every Cauchy product through the custom autograd.Function (threshold 0) and split
    the batch into chunks of ``chunk`` samples (with and without autograd recording)."""
    from torch_hyper import _series

    monkeypatch.setattr(_series, "_LOOP_THRESHOLD", 0)
    monkeypatch.setattr(_rnea, "CHUNK", chunk)
    monkeypatch.setattr(_rnea, "GRAD_CHUNK", chunk)


def test_cauchy_pair_dot_gradcheck(monkeypatch):
    from torch_hyper import _series
    from torch_hyper.dynamics._cauchy import cauchy_pair_dot

    monkeypatch.setattr(_series, "_LOOP_THRESHOLD", 0)
    gen = torch.Generator().manual_seed(21)
    for order, sa, sb, axis in [
        (3, (2, 3, 5), (2, 3, 5), 1),  # same shapes, pair on axis 1
        (4, (1, 2, 1, 5), (3, 2, 3, 5), -3),  # a broadcasts (the rotation's trig factor)
        (2, (2, 2, 1, 3), (2, 2, 3, 3), -3),
    ]:
        a = torch.randn((order + 1,) + sa, generator=gen, dtype=torch.float64, requires_grad=True)
        b = torch.randn((order + 1,) + sb, generator=gen, dtype=torch.float64, requires_grad=True)

        def f(x, y, axis=axis):
            return cauchy_pair_dot(x, y, axis)

        assert torch.autograd.gradcheck(f, (a, b))
        # the double backward (the backward is built of differentiable ops)
        assert torch.autograd.gradgradcheck(f, (a, b))


@pytest.mark.parametrize("identity", [False, True])
def test_rotate_series_gradcheck(monkeypatch, identity):
    from torch_hyper import _series
    from torch_hyper.dynamics._cauchy import rotate_series

    gen = torch.Generator().manual_seed(21)
    x = torch.randn(3, 2, 3, 3, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    trig = torch.randn(3, 2, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    m_y = None if identity else torch.randn(3, 3, generator=gen, dtype=torch.float64)
    m_uu = torch.randn(6, 3, generator=gen, dtype=torch.float64)
    # the reference: the Cauchy products written out coefficient by coefficient
    y = x if m_y is None else torch.einsum("rc,...cb->...rb", m_y, x)
    uu = torch.einsum("rc,...cb->...rb", m_uu, x).unflatten(-2, (2, 3))
    tv = trig[:, None, None, :, None, :]
    ref = torch.stack(
        [y[j] + sum((tv[p] * uu[j - p]).sum(-3) for p in range(j + 1)) for j in range(3)]
    )
    monkeypatch.setattr(_series, "_LOOP_THRESHOLD", 0)  # the custom autograd.Function
    out = rotate_series(x, trig, m_y, m_uu)
    np.testing.assert_allclose(out.detach().numpy(), ref.detach().numpy(), atol=1e-13)

    def f(x, trig):
        return rotate_series(x, trig, m_y, m_uu)

    assert torch.autograd.gradcheck(f, (x, trig))
    assert torch.autograd.gradgradcheck(f, (x, trig))


def test_cauchy_pair_dot_bad_pair_axis_is_a_clear_error():
    from torch_hyper.dynamics._cauchy import cauchy_pair_dot

    with pytest.raises(ValueError, match="pair axis"):
        cauchy_pair_dot(torch.zeros(3, 3, 4), torch.zeros(3, 3, 4), 1)


@pytest.mark.parametrize("order", [3, 4, 5])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fast_backward_matches_autograd_and_central_differences(monkeypatch, order, dtype):
    model = D.from_urdf(IIWA, dtype=dtype)
    gen = torch.Generator().manual_seed(30 + order)
    qc = (0.7 * torch.randn(order + 1, 11, 7, generator=gen, dtype=torch.float64)).to(dtype)
    w = torch.randn(order - 1, 11, 7, generator=gen, dtype=torch.float64).to(dtype)

    def loss(x):
        return (model.inverse_dynamics_coeffs(x) * w).sum()

    # plain autograd of the same formulation (torch's own backward of every op): the default
    # threshold keeps these small operands off the custom Function
    x = qc.clone().requires_grad_(True)
    (g_plain,) = torch.autograd.grad(loss(x), x)
    _force_fast_path(monkeypatch, 4)  # 11 samples: chunks 4, 4, 3
    x = qc.clone().requires_grad_(True)
    (g_fast,) = torch.autograd.grad(loss(x), x)
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    scale = g_plain.abs().max().item()
    np.testing.assert_allclose(g_fast.numpy(), g_plain.numpy(), rtol=tol, atol=tol * scale)
    if dtype == torch.float64:
        h = 1e-6
        for _ in range(2):
            d = torch.randn(qc.shape, generator=gen, dtype=torch.float64)
            with torch.no_grad():
                fd = (loss(qc + h * d) - loss(qc - h * d)) / (2 * h)
            np.testing.assert_allclose((g_fast * d).sum().item(), fd.item(), rtol=1e-7)


def test_fast_backward_under_torch_func(monkeypatch):
    model = D.from_urdf(IIWA)
    gen = torch.Generator().manual_seed(40)
    qc = 0.7 * torch.randn(4, 6, 7, generator=gen, dtype=torch.float64)
    w = torch.randn(2, 6, 7, generator=gen, dtype=torch.float64)

    def loss(x):
        return (model.inverse_dynamics_coeffs(x) * w).sum()

    h = 1e-6
    d = torch.randn(qc.shape, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        fd = ((loss(qc + h * d) - loss(qc - h * d)) / (2 * h)).item()
    _force_fast_path(monkeypatch, 4)
    g = torch.func.grad(loss)(qc)
    np.testing.assert_allclose((g * d).sum().item(), fd, rtol=1e-7)
    # vmap over a leading batch of trajectories, and per-trajectory gradients
    qs = torch.stack([qc, 0.5 * qc])
    taus = torch.func.vmap(model.inverse_dynamics_coeffs)(qs)
    for k in range(2):
        np.testing.assert_allclose(
            taus[k].numpy(), model.inverse_dynamics_coeffs(qs[k]).numpy(), rtol=1e-12, atol=1e-12
        )
    gs = torch.func.vmap(torch.func.grad(loss))(qs)
    np.testing.assert_allclose(gs[0].numpy(), g.numpy(), rtol=1e-12, atol=1e-12)


def test_a_first_call_under_inference_mode_serves_later_gradients() -> None:
    """A model's constants are made on its first call; made under ``torch.inference_mode()``
    they must still serve later calls under autograd (an inference tensor cannot be saved for
    backward), with the values a model used only outside inference mode gives."""
    urdf = iiwa7().urdf_path
    g = torch.Generator().manual_seed(21)
    q = torch.randn(6, 7, generator=g, dtype=torch.float64)
    qc = torch.randn(4, 6, 7, generator=g, dtype=torch.float64)
    fresh, ref = D.from_urdf(urdf), D.from_urdf(urdf)
    with torch.inference_mode():
        tau_inf = fresh.inverse_dynamics(q, q, q)
        series_inf = fresh.inverse_dynamics(th.HyperTensor.from_coeffs(qc)).coeffs
    torch.testing.assert_close(tau_inf, ref.inverse_dynamics(q, q, q), rtol=0, atol=0)
    torch.testing.assert_close(
        series_inf, ref.inverse_dynamics(th.HyperTensor.from_coeffs(qc)).coeffs, rtol=0, atol=0
    )
    for model in (fresh, ref):
        qg, cg = q.clone().requires_grad_(True), qc.clone().requires_grad_(True)
        model.inverse_dynamics(qg, qg, qg).square().sum().backward()
        model.inverse_dynamics(th.HyperTensor.from_coeffs(cg)).coeffs.square().sum().backward()
        if model is fresh:
            got = (qg.grad, cg.grad)
    torch.testing.assert_close(got[0], qg.grad, rtol=0, atol=0)
    torch.testing.assert_close(got[1], cg.grad, rtol=0, atol=0)


def test_joint_values_as_lists_take_the_models_dtype() -> None:
    """Lists were made float32 by torch.as_tensor and refused by a float64 model with a
    misleading dtype message."""
    model = D.from_urdf(IIWA)
    q = [0.1, -0.3, 0.2, 1.1, -0.4, 0.5, 0.0]
    qd = [0.2] * 7
    qdd = [-0.1] * 7
    as_tensors = [torch.tensor(v, dtype=torch.float64) for v in (q, qd, qdd)]
    torch.testing.assert_close(
        model.inverse_dynamics(q, qd, qdd), model.inverse_dynamics(*as_tensors), rtol=0, atol=0
    )
    torch.testing.assert_close(
        model.gravity_torques(q), model.gravity_torques(as_tensors[0]), rtol=0, atol=0
    )
