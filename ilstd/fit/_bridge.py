"""The narrow JAX ↔ Dr.Jit bridge: ``jax.custom_jvp`` around ``jax.pure_callback``.

The value comes from one Dr.Jit evaluation of the model, the Jacobian from Dr.Jit
forward-mode AD (one ``dr.forward_from`` per nonlinear parameter σ, γ, ni over the same
recorded graph; the Kd columns are analytic, :meth:`~ilstd.fit._model.Model.value_and_jacobian`),
so JAX never sees the physics (docs/theory/fitting.md#solver-bridge).  Parameter values
enter Dr.Jit through ``dr.opaque``, so new values reuse the compiled kernels.
"""
from __future__ import annotations

import drjit as dr
import jax
import jax.numpy as jnp
import numpy as np
from drjit.llvm.ad import Float

__all__ = ["make_residual_fn", "value_and_jacobian"]


def _to_numpy(y):
    """Array3f (N lanes; NumPy layout (3, N)) -> (3N,), channel-major."""
    return np.asarray(y.numpy(), dtype=np.float64).ravel()


def value_and_jacobian(model, theta, dtype=np.float64):
    """Residuals ``r`` (3N,) and Jacobian ``J`` (3N × n_free) at ``theta``
    (:meth:`~ilstd.fit._model.Model.value_and_jacobian`)."""
    return model.value_and_jacobian(theta, dtype=dtype)


def value_and_jacobian_generic(model, theta, dtype=np.float64):
    """The same by brute force: one ``dr.forward_from`` per free parameter over the recorded
    graph of :meth:`~ilstd.fit._model.Model.residual` (a cross-check of the fast path)."""
    ps = [dr.opaque(Float, float(t)) for t in np.asarray(theta, dtype=np.float64)]
    for p in ps:
        dr.enable_grad(p)
    y = model.residual(ps)
    dr.eval(y)
    jac = np.empty((model.n_out, len(ps)), dtype)
    for i, p in enumerate(ps):
        dr.forward_from(p, flags=dr.ADFlag.ClearInterior | dr.ADFlag.ClearInput)
        jac[:, i] = _to_numpy(dr.grad(y))
        dr.clear_grad(y)
    return _to_numpy(dr.detach(y)), jac


def make_residual_fn(model, on_eval=None, dtype=None):
    """``r(theta)``: JAX function (n_free,) -> (3N,) for a :class:`~ilstd.fit._model.Model`.

    ``on_eval(loss)`` is called with ``½‖r‖²`` after every host evaluation (history).
    """
    n_params = len(model.free)
    n_out = model.n_out

    # fixed when the function is built: callbacks run on JAX host threads, where a
    # thread-local ``jax.enable_x64`` context of the caller is not visible
    # (the caller passes ``dtype``; default: JAX's canonical float in the current context)
    _dt = np.dtype(dtype if dtype is not None else jax.dtypes.canonicalize_dtype(np.float64))

    def dtype():   # noqa: F811
        return _dt

    def record(r):
        if on_eval is not None:
            on_eval(0.5 * float(np.dot(r, r)))

    x64 = _dt == np.float64

    def host_value(theta):
        with jax.enable_x64(x64):      # the callback thread must return our dtype
            return _host_value(theta)

    def host_value_jac(theta):
        with jax.enable_x64(x64):
            return _host_value_jac(theta)

    def _host_value(theta):
        r = model.value(theta)
        record(r)
        return r.astype(dtype())

    def _host_value_jac(theta):
        r, jac = model.value_and_jacobian(theta, dtype=dtype())
        record(r)
        return r.astype(dtype()), jac

    @jax.custom_jvp
    def fn(theta):
        return jax.pure_callback(host_value, jax.ShapeDtypeStruct((n_out,), dtype()), theta,
                                 vmap_method="sequential")

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (theta,), (t,) = primals, tangents
        y, jac = jax.pure_callback(
            host_value_jac, (jax.ShapeDtypeStruct((n_out,), dtype()),
                             jax.ShapeDtypeStruct((n_out, n_params), dtype())),
            theta, vmap_method="sequential")
        return y, jac @ jnp.asarray(t, jac.dtype)

    return fn
