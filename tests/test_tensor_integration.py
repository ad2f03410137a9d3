"""HyperTensor in the rest of torch: nn.Module, DataLoader collation, copying, autograd and
storage queries on the wrapper, torch.func transforms. Each test is a finding of the integration
probe; references are plain torch on the coefficient stacks or closed forms."""

from __future__ import annotations

import copy
import io

import pytest
import torch

import torch_hyper as th

f64 = torch.float64


def _coeffs() -> torch.Tensor:
    """(4, 2) an order-3 coefficient stack with nonzero higher coefficients."""
    return torch.tensor([[0.3, -0.7], [1.0, 0.5], [0.25, -2.0], [0.125, 3.0]], dtype=f64)


class _WithBuffer(torch.nn.Module):
    def __init__(self, b: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("b", b)


# ------------------------------------------------------------------ nn.Module state dicts
def test_load_state_dict_loads_hyper_buffers_and_refuses_a_series_into_a_plain_one():
    """Finding: load_state_dict into a HyperTensor buffer failed on `is_meta`, then on copy_,
    which had no rule. It now loads the series exactly (in place, as for a plain buffer, and
    with assign=True, also through torch.save with weights_only=True); a series into a plain
    buffer is refused (its derivatives would be lost), the plain buffer untouched."""
    src = _WithBuffer(th.HyperTensor(_coeffs()))
    dst = _WithBuffer(th.constant(torch.zeros(2, dtype=f64), 3))
    kept = dst.b
    dst.load_state_dict(src.state_dict())
    assert dst.b is kept  # copied in place, as torch does for a plain buffer
    torch.testing.assert_close(dst.b.coeffs, _coeffs(), rtol=0, atol=0)
    buf = io.BytesIO()
    torch.save(src.state_dict(), buf)
    buf.seek(0)
    fresh = _WithBuffer(th.constant(torch.zeros(2, dtype=f64), 3))
    fresh.load_state_dict(torch.load(buf, weights_only=True), assign=True)
    assert isinstance(fresh.b, th.HyperTensor)
    torch.testing.assert_close(fresh.b.coeffs, _coeffs(), rtol=0, atol=0)
    # a series of another order into a hyper buffer: refused, the buffer untouched
    other = _WithBuffer(th.constant(torch.ones(2, dtype=f64), 2))
    with pytest.raises(RuntimeError, match="order"):
        other.load_state_dict(src.state_dict())
    assert other.b.coeffs.tolist() == [[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
    plain = _WithBuffer(torch.full((2,), 5.0, dtype=f64))
    with pytest.raises(RuntimeError, match="derivatives"):
        plain.load_state_dict(src.state_dict())
    assert type(plain.b) is torch.Tensor and plain.b.tolist() == [5.0, 5.0]


def test_copy_writes_the_series_as_setitem_does():
    """``x.copy_(src)``: broadcast and cast to x's dtype like torch's copy_; a plain source is
    a constant series (higher coefficients zero), a hyper one copies every coefficient."""
    x = th.HyperTensor(torch.zeros(4, 2, 3, dtype=f64))
    row = th.HyperTensor(torch.arange(12.0, dtype=torch.float32).view(4, 3))
    assert x.copy_(row) is x
    ref = row.coeffs.to(f64)[:, None, :].expand(4, 2, 3)
    torch.testing.assert_close(x.coeffs, ref, rtol=0, atol=0)
    x.copy_(torch.full((3,), 2.5))
    assert x.coeffs[0].eq(2.5).all() and x.coeffs[1:].eq(0).all()
    with pytest.raises(RuntimeError):
        x.copy_(torch.zeros(4, dtype=f64))  # does not broadcast: torch's own error


def test_module_conversions_and_metadata_queries_answer_for_the_logical_tensor():
    """Finding: is_meta/is_cpu/is_sparse/is_nested, torch.numel, torch.is_floating_point and
    dir() raised; they are metadata of the logical tensor (the primal's answers)."""
    x = th.HyperTensor(_coeffs())
    p = x.primal
    assert (x.is_meta, x.is_cpu, x.is_sparse, x.is_nested, x.is_quantized) == (
        p.is_meta,
        p.is_cpu,
        p.is_sparse,
        p.is_nested,
        p.is_quantized,
    )
    assert torch.numel(x) == p.numel() == 2 and x.itemsize == p.itemsize
    assert torch.is_floating_point(x) and not torch.is_complex(x)
    assert "coeff" in dir(x) and "primal" in dir(x)
    m = _WithBuffer(x).to("meta")
    assert m.b.is_meta and m.b.coeffs.is_meta and tuple(m.b.coeffs.shape) == (4, 2)
    h = _WithBuffer(th.HyperTensor(_coeffs())).half()
    torch.testing.assert_close(h.b.coeffs, _coeffs().half(), rtol=0, atol=0)


def test_nn_parameter_of_a_hyper_tensor_is_refused():
    """Finding: nn.Parameter(x) built a HyperTensor flagged as a parameter, which then failed
    deep inside Module.__setattr__ (grad_fn); optimisers would need p.grad of a series."""
    x = th.HyperTensor(_coeffs())
    with pytest.raises(NotImplementedError, match=r"nn\.Parameter\(HyperTensor\).*x\.coeffs"):
        torch.nn.Parameter(x)
    assert not isinstance(x, torch.nn.Parameter)
    # the suggested route: a plain parameter of coefficients, trained by an optimiser
    m = torch.nn.Module()
    m.c = torch.nn.Parameter(_coeffs())
    torch.sin(th.HyperTensor(m.c)).coeff(2).sum().backward()
    c0, c1, c2 = _coeffs()[:3]
    # coeff 2 of sin(c0 + c1 e + c2 e^2 + ...) is cos(c0) c2 - sin(c0) c1^2 / 2
    want = torch.stack(
        [
            -torch.sin(c0) * c2 - torch.cos(c0) * c1**2 / 2,
            -torch.sin(c0) * c1,
            torch.cos(c0),
            torch.zeros(2, dtype=f64),
        ]
    )
    torch.testing.assert_close(m.c.grad, want)


# --------------------------------------------------------------------- DataLoader collation
def test_default_collate_stacks_series():
    """Finding: default_collate of HyperTensors raised on `is_nested`."""
    xs = [th.HyperTensor(_coeffs() * (i + 1)) for i in range(3)]
    got = torch.utils.data.default_collate([{"q": x} for x in xs])["q"]
    assert isinstance(got, th.HyperTensor)
    torch.testing.assert_close(got.coeffs, torch.stack([_coeffs() * (i + 1) for i in range(3)], 1))


# ----------------------------------------------------------------------------- copying
def test_copy_copy_has_its_own_autograd_identity_like_a_plain_tensor():
    """Finding: copy.copy(x) shared the coefficient tensor object itself, so requires_grad_()
    on the copy switched it on for the original (a plain tensor's copy has its own)."""
    plain = _coeffs()
    x = th.HyperTensor(plain.clone())
    pc, xc = copy.copy(plain), copy.copy(x)
    pc.requires_grad_()
    xc.requires_grad_()
    assert plain.requires_grad is False and x.coeffs.requires_grad is False
    # shared memory, as copy.copy of a plain tensor
    pc.detach()[1, 0] = 9.0
    xc.coeffs.detach()[1, 0] = 9.0
    torch.testing.assert_close(x.coeffs, plain, rtol=0, atol=0)
    assert x.coeffs[1, 0] == 9.0


# ------------------------------------------------- autograd and storage on the wrapper itself
@pytest.mark.parametrize(
    "call",
    [
        lambda x: x.grad,
        lambda x: x.is_leaf,
        lambda x: x.grad_fn,
        lambda x: x.backward(torch.ones(2, dtype=f64)),
        lambda x: setattr(x, "requires_grad", True),
        lambda x: x.data,
        lambda x: torch.autograd.grad(torch.sin(x), x.coeffs, torch.ones(2, dtype=f64)),
    ],
    ids=["grad", "is_leaf", "grad_fn", "backward", "set_requires_grad", "data", "autograd.grad"],
)
def test_autograd_on_the_wrapper_raises_pointing_to_coeffs(call):
    """Finding: these raised the generic "use x.primal" hint, which points away from the
    coefficient stack that carries autograd."""
    x = th.HyperTensor(_coeffs().requires_grad_())
    with pytest.raises(NotImplementedError, match=r"not an autograd node.*x\.coeffs\.grad"):
        call(x)


@pytest.mark.parametrize(
    "name", ["storage", "untyped_storage", "data_ptr", "stride", "is_contiguous", "share_memory_"]
)
def test_storage_queries_raise_pointing_to_coeffs(name):
    """Finding: generic "use x.primal" hint; the wrapper owns no storage at all."""
    x = th.HyperTensor(_coeffs())
    with pytest.raises(NotImplementedError, match=rf"Tensor\.{name} .*owns no storage.*x\.coeffs"):
        getattr(x, name)()


# ------------------------------------------------------------------- torch.func transforms
@pytest.mark.filterwarnings("ignore:To copy construct from a tensor")
def test_hyper_tensor_across_vmap_raises_naming_the_transform():
    """Finding: vmap over a HyperTensor argument raised `aten op aten.sin.default reached a
    HyperTensor below __torch_function__` with no hint; the supported route (series built
    inside the transform) matches the closed form."""
    x = th.HyperTensor(_coeffs())
    with pytest.raises(NotImplementedError, match=r"torch\.func transform.*x\.coeffs"):
        torch.func.vmap(torch.sin)(x)
    with pytest.raises(NotImplementedError, match=r"torch\.tensor\(x\)"):
        torch.tensor(x)
    t0 = torch.tensor([0.3, -1.2, 2.0], dtype=f64)
    got = torch.func.vmap(lambda t: torch.exp(2 * th.variable(t, 3)).derivative(3))(t0)
    torch.testing.assert_close(got, 8 * torch.exp(2 * t0))


@pytest.mark.parametrize(
    "call, ref",
    [
        (lambda x, y: torch.sin(input=x), lambda x, y: torch.sin(x)),
        (lambda x, y: torch.exp(input=x), lambda x, y: torch.exp(x)),
        (lambda x, y: torch.add(input=x, other=y), lambda x, y: x + y),
        (lambda x, y: torch.add(x, other=y, alpha=2.0), lambda x, y: x + 2.0 * y),
        (lambda x, y: x.mul(other=y), lambda x, y: x * y),
        (lambda x, y: torch.atan2(input=x, other=y), lambda x, y: torch.atan2(x, y)),
        (lambda x, y: torch.pow(x, exponent=3), lambda x, y: x * x * x),
        (lambda x, y: x.pow(exponent=y), lambda x, y: torch.exp(y * torch.log(x))),
        (lambda x, y: torch.sum(input=x, dim=0), lambda x, y: x[0] + x[1]),
        (lambda x, y: torch.clamp(input=x, min=0.4), lambda x, y: torch.maximum(x, 0.4 + 0 * x)),
        (lambda x, y: torch.where(x.primal > 0.4, input=x, other=y), lambda x, y: _pick(x, y)),
    ],
    ids=[
        "sin",
        "exp",
        "add",
        "add-alpha",
        "mul-method",
        "atan2",
        "pow",
        "pow-method",
        "sum",
        "clamp",
        "where",
    ],
)
def test_operands_given_by_keyword_as_torch_allows(call, ref):
    """Finding: torch.sin(input=x), torch.add(x, other=y), x.pow(exponent=2)... raised
    TypeError from the rule (valid torch calls); they now equal the positional call (the
    references are built from other ops, never the same call)."""
    x = th.HyperTensor(torch.tensor([[0.3, 0.5], [1.0, -0.5], [0.25, 2.0], [0.1, -0.3]]).T.T)
    y = th.HyperTensor(torch.tensor([[0.7, 0.2], [0.5, 1.5], [-1.0, 0.5], [0.2, 0.1]]))
    torch.testing.assert_close(call(x, y).coeffs, ref(x, y).coeffs, rtol=1e-12, atol=1e-12)


def _pick(x: th.HyperTensor, y: th.HyperTensor) -> th.HyperTensor:
    out = th.HyperTensor(y.coeffs.clone())
    out[1] = x[1]  # primal 0.5 > 0.4 in the second entry only
    return out


def test_sparse_coefficient_stack_refused():
    """Finding: HyperTensor(sparse stack) was accepted with the wrapper reporting a strided
    layout; it is refused naming to_dense (the dense stack is accepted and equal)."""
    dense = _coeffs()
    with pytest.raises(TypeError, match="to_dense"):
        th.HyperTensor(dense.to_sparse())
    with pytest.raises(TypeError, match="strided"):
        th.HyperTensor.from_coeffs(dense.to_sparse_csr())
    assert th.HyperTensor(dense.to_sparse().to_dense()).coeffs.equal(dense)
