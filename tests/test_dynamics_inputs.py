"""Model inputs that torch_hyper.dynamics cannot use as given: parameters that require grad,
URDF Coulomb friction, inertias of no rigid body, negative damping.

References: Pinocchio's ``rnea`` (which ignores ``<dynamics friction>`` and accepts any
inertia), MuJoCo's compiler (which refuses inertias that violate ``A + B >= C``), central
differences, and literal expected names.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_hyper import dynamics as D
from torch_hyper.robots import iiwa7

from ._pin import PinModel

IIWA = str(iiwa7().urdf_path)
DATA = Path(__file__).parent / "data"

_INERTIA = 'ixx="{}" ixy="{}" ixz="{}" iyy="{}" iyz="{}" izz="{}"'


def two_link(
    inertia=(0.1, 0.0, 0.0, 0.12, 0.0, 0.08),
    rpy="0.3 -0.2 0.5",
    dyn1="",
    dyn2="",
    base_inertia=None,
) -> str:
    """Links a (inertia in a rotated frame, filled in per test) and b; revolute j1, j2."""
    base = (
        '<link name="base"/>'
        if base_inertia is None
        else '<link name="base"><inertial><mass value="1"/>'
        f"<inertia {_INERTIA.format(*base_inertia)}/></inertial></link>"
    )
    return f"""<robot name="two">
{base}
<link name="a"><inertial><origin xyz="0.1 0.05 0.2" rpy="{rpy}"/><mass value="2"/>
<inertia {_INERTIA.format(*inertia)}/></inertial></link>
<link name="b"><inertial><origin xyz="0 0.1 0.3"/><mass value="1.5"/>
<inertia ixx="0.05" ixy="0.01" ixz="0" iyy="0.06" iyz="0" izz="0.07"/></inertial></link>
<joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
<origin xyz="0 0 0.2"/><axis xyz="0 0 1"/>{dyn1}
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
<origin xyz="0.3 0 0.1" rpy="0.4 0 0"/><axis xyz="0 1 0"/>{dyn2}
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def _build_quietly(*args, **kw) -> D.RigidBodyModel:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return D.from_urdf(*args, **kw)


def _only_warning(record) -> str:
    """The one warning recorded, checked to point at this file (the user's call)."""
    assert len(record) == 1, [str(w.message) for w in record]
    (w,) = record
    assert issubclass(w.category, UserWarning)
    assert w.filename == __file__
    msg = str(w.message)
    assert "\n" not in msg
    return msg


def _states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(3, n)) for _ in range(3)]


def _assert_matches_pinocchio(model: D.RigidBodyModel, text: str) -> None:
    ref = PinModel(text, model.joint_names)
    for q, v, a in _states(model.dof):
        tau = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a))).numpy()
        want = ref.rnea(q, v, a)
        np.testing.assert_allclose(tau, want, rtol=0, atol=1e-12 * (1 + np.abs(want).max()))


# --------------------------------------------------------- model parameters that require grad
def test_gravity_and_armature_that_require_grad_are_refused():
    """Fails before the fix: they were silently detached (no gradient, no word)."""
    g = torch.tensor([0.0, 0.0, -9.81], dtype=torch.float64, requires_grad=True)
    arm = torch.full((7,), 0.1, dtype=torch.float64, requires_grad=True)
    for kw, name in [
        ({"gravity": g}, "gravity"),
        ({"gravity": [g[0], 0.0, -9.81]}, "gravity"),  # one entry of a list
        ({"armature": arm}, "armature"),
        ({"armature": arm[0]}, "armature"),  # a scalar for every joint
    ]:
        with pytest.raises(ValueError) as e:
            D.from_urdf(IIWA, **kw)
        msg = _one_line(e)
        assert f"{name} requires grad" in msg and f"{name}.detach()" in msg, msg
    # the detached values build the model the plain numbers build
    q, v, a = (torch.tensor(x) for x in _states(7)[0])
    want = D.from_urdf(IIWA, gravity=(0.0, 0.0, -9.81), armature=[0.1] * 7)
    got = D.from_urdf(IIWA, gravity=g.detach(), armature=arm.detach())
    torch.testing.assert_close(got.inverse_dynamics(q, v, a), want.inverse_dynamics(q, v, a))


def test_payload_numbers_that_require_grad_are_refused():
    """Fails before the fix: mass, com and inertia were silently detached (``float()``,
    ``tolist()``)."""
    model = D.from_urdf(IIWA)
    one = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
    com = torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64, requires_grad=True)
    ine = (0.01 * torch.eye(3, dtype=torch.float64)).requires_grad_(True)
    for args, name in [
        ((one,), "mass"),
        ((1.0, com), "com"),
        ((1.0, (0.0, 0.0, 0.05), ine), "inertia"),
    ]:
        with pytest.raises(ValueError) as e:
            model.with_payload("iiwa_link_ee", *args)
        msg = _one_line(e)
        assert f"{name} requires grad" in msg and f"{name}.detach()" in msg, msg


def test_armature_and_damping_fitted_outside_the_model_match_central_differences():
    """Guard for the way the refusals point to (passed before the fix): armature and damping
    enter linearly, so ``tau + a * qdd + d * qd`` of a model built without them is
    differentiable in ``a`` and ``d``; its gradient matches central differences, and its
    value the model built with them."""
    damped = open(IIWA).read().replace("</joint>", '<dynamics damping="0.4"/></joint>')
    base = D.from_urdf(damped)
    q, v, a = (torch.tensor(x) for x in _states(7, seed=1)[0])
    rigid = base.inverse_dynamics(q, v, a)
    arm0 = torch.linspace(0.1, 0.7, 7, dtype=torch.float64)
    d0 = torch.full((7,), 0.4, dtype=torch.float64)

    def loss(arm: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return ((rigid + arm * a + d * v) ** 2).sum()

    full = D.from_urdf(damped, damping=True, armature=arm0.tolist())
    torch.testing.assert_close(rigid + arm0 * a + d0 * v, full.inverse_dynamics(q, v, a))
    arm, d = arm0.clone().requires_grad_(True), d0.clone().requires_grad_(True)
    ga, gd = torch.autograd.grad(loss(arm, d), (arm, d))
    h = 1e-3  # the loss is quadratic: central differences are exact up to rounding
    for k in range(7):
        e = torch.zeros(7, dtype=torch.float64)
        e[k] = h
        fa = (loss(arm0 + e, d0) - loss(arm0 - e, d0)) / (2 * h)
        fd = (loss(arm0, d0 + e) - loss(arm0, d0 - e)) / (2 * h)
        assert math.isclose(float(ga[k]), float(fa), rel_tol=1e-7, abs_tol=1e-7)
        assert math.isclose(float(gd[k]), float(fd), rel_tol=1e-7, abs_tol=1e-7)


# ------------------------------------------------------------------------- damping and friction
def test_damping_is_a_flag():
    """Fails before the fix: per-joint values or a number read as the flag True (the URDF's
    coefficients, here zeros: a silent wrong number); a tensor gave torch's 'Boolean value
    of Tensor ... is ambiguous'."""
    for value in ([0.5] * 7, 0.5, 1, torch.full((7,), 0.5, requires_grad=True)):
        with pytest.raises(TypeError) as e:
            D.from_urdf(IIWA, damping=value)
        msg = _one_line(e)
        assert "damping is a flag" in msg and "d * qd" in msg, msg


def test_negative_damping_is_refused_where_it_is_used():
    """Fails before the fix: a negative <dynamics damping> fed energy in without a word."""
    text = two_link(dyn2='<dynamics damping="-0.3"/>')
    with pytest.raises(ValueError) as e:
        D.from_urdf(text, damping=True)
    msg = _one_line(e)
    assert "'j2' (-0.3)" in msg and "'j1'" not in msg and ">= 0" in msg, msg
    # not used (the default): the rigid-body torques, Pinocchio's
    _assert_matches_pinocchio(_build_quietly(text), text)


def test_negative_armature_is_refused():
    """Guard (passed before the fix): a negative rotor inertia is refused."""
    for arm in (-0.1, [0.1, -0.2]):
        with pytest.raises(ValueError) as e:
            D.from_urdf(two_link(), armature=arm)
        assert "non-negative" in _one_line(e)


def test_friction_warns_once_naming_the_joints():
    """Fails before the fix: a non-zero <dynamics friction> was ignored without a word."""
    text = two_link(
        dyn1='<dynamics damping="0.2" friction="0"/>',
        dyn2='<dynamics damping="0.1" friction="0.25"/>',
    )
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model = D.from_urdf(text, damping=True)
    msg = _only_warning(record)
    assert "'j2' (0.25)" in msg and "'j1'" not in msg and "not modelled" in msg, msg
    # the torques omit friction, as Pinocchio's rnea; damping is used (0.2 qd_1 + 0.1 qd_2)
    ref = PinModel(text, model.joint_names)
    for q, v, a in _states(2):
        tau = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a))).numpy()
        want = ref.rnea(q, v, a) + np.array([0.2, 0.1]) * v
        np.testing.assert_allclose(tau, want, rtol=0, atol=1e-12 * (1 + np.abs(want).max()))
    # documented where damping is
    for doc in (D.from_urdf.__doc__, D.RigidBodyModel.__doc__):
        assert "<dynamics friction>" in " ".join(str(doc).split()), doc
        assert "not modelled" in str(doc)


def test_friction_absent_or_zero_does_not_warn():
    """Guard (passed before the fix): no warning without Coulomb friction, the vendored UR5's
    friction="0.0" included."""
    _build_quietly(two_link(dyn1='<dynamics friction="0.0"/>', dyn2="<dynamics/>"))
    _build_quietly(DATA / "ur5" / "ur5.urdf")


# ------------------------------------------------------------------------------------ inertias
def _rotated(moments, rpy=(0.4, -0.7, 1.2)) -> tuple[float, ...]:
    """The six URDF entries of diag(moments) seen in a rotated frame (off-diagonal terms)."""
    cr, sr, cp, sp, cy, sy = (f(x) for x in rpy for f in (math.cos, math.sin))
    r = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    i = r @ np.diag(moments) @ r.T
    return tuple(float(x) for x in (i[0, 0], i[0, 1], i[0, 2], i[1, 1], i[1, 2], i[2, 2]))


_BAD = {
    "triangle": _rotated((0.1, 0.1, 0.3)),
    "negative": (-0.1, 0.0, 0.0, 0.2, 0.0, 0.2),
}
_GOOD = {
    "full": _rotated((0.1, 0.15, 0.2)),
    "plate": (0.1, 0.0, 0.0, 0.2, 0.0, 0.3),  # A + B = C: a flat plate
    "cad_rounding": (0.1, 0.0, 0.0, 0.1, 0.0, 0.2 * (1 + 1e-11)),
    "rod": (0.0, 0.0, 0.0, 0.2, 0.0, 0.2),  # a slender rod along x
    "point": (0.0,) * 6,  # a point mass
}


def _mujoco_compiles(text: str) -> bool:
    mujoco = pytest.importorskip("mujoco")
    try:
        mujoco.MjModel.from_xml_string(text)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("which", sorted(_BAD))
def test_inertia_of_no_rigid_body_warns_naming_the_link(which):
    """Fails before the fix: accepted without a word. MuJoCo refuses the same model; the
    torques are computed as given (Pinocchio's, which accepts it)."""
    text = two_link(inertia=_BAD[which])
    assert not _mujoco_compiles(text)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model = D.from_urdf(text)
    msg = _only_warning(record)
    assert "links 'a' (" in msg and "'b'" not in msg and "as given" in msg, msg
    assert ("one is negative" if which == "negative" else "A + B >= C") in msg, msg
    _assert_matches_pinocchio(model, text)


@pytest.mark.parametrize("which", sorted(_GOOD))
def test_inertia_of_a_rigid_body_does_not_warn(which):
    """Guard (passed before the fix): full tensors, the limits A + B = C (plate, rod, point
    mass) and CAD rounding build without a word."""
    text = two_link(inertia=_GOOD[which])
    if which == "full":
        assert _mujoco_compiles(text)
    _assert_matches_pinocchio(_build_quietly(text), text)


def test_inertia_warning_names_every_bad_moving_link_once():
    """Fails before the fix: no warning. One warning for the model, naming both bad moving
    links; an inertia on the fixed base enters no torque and is not named."""
    text = two_link(inertia=_BAD["negative"], base_inertia=_BAD["triangle"]).replace(
        'ixx="0.05" ixy="0.01" ixz="0" iyy="0.06" iyz="0" izz="0.07"',
        'ixx="0.01" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.08"',
    )  # link b: 0.01 + 0.06 < 0.08
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        D.from_urdf(text)
    msg = _only_warning(record)
    assert "'a' (principal moments -0.1, 0.2, 0.2: one is negative)" in msg, msg
    assert "'b' (principal moments 0.01, 0.06, 0.08 violate A + B >= C)" in msg, msg
    assert "'base'" not in msg, msg


def test_payload_inertia_of_no_rigid_body_warns():
    """Fails before the fix: accepted without a word."""
    model = D.from_urdf(IIWA)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.with_payload("iiwa_link_ee", 1.0, inertia=np.diag([0.01, 0.01, 0.05]).tolist())
    msg = _only_warning(record)
    assert "'iiwa_link_ee'" in msg and "A + B >= C" in msg, msg
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.with_payload("iiwa_link_ee", 1.0, inertia=np.diag([0.01, 0.02, 0.03]).tolist())


def test_negative_mass_is_refused_naming_the_link():
    """Guard (passed before the fix): a negative mass is an error that names its link."""
    text = two_link().replace('<mass value="1.5"/>', '<mass value="-1.5"/>')
    with pytest.raises(ValueError) as e:
        D.from_urdf(text)
    msg = _one_line(e)
    assert "link 'b'" in msg and "negative" in msg, msg


@pytest.mark.parametrize("path", [IIWA, DATA / "ur5" / "ur5.urdf", DATA / "wx250s" / "wx250s.urdf"])
def test_shipped_and_vendored_urdfs_do_not_warn(path):
    """Guard (passed before the fix): the iiwa 7 and the vendored UR5 and WX250s build without
    a word."""
    _build_quietly(Path(path), damping=True)
