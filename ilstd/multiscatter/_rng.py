"""A counter-based random number generator on Dr.Jit ``UInt32`` arrays.

Mitsuba hands a BSDF only three random numbers (``sample1``, ``sample2``) in
``sample`` and none in ``eval``.  The random walk of :mod:`ilstd.multiscatter`
needs a few per bounce, so it derives them from a *key* hashed from the bits of
the inputs (the sample numbers, or the two directions for a deterministic
``eval``, as pbrt-v4's ``CoatedDiffuse`` does) and a *counter*:

    u_k = to_unit(pcg_hash(pcg_hash(key ^ c_k))),   c_k = pcg_hash(k + 0x9E3779B9),

with ``pcg_hash`` the PCG-RXS-M-XS 32-bit output permutation of Jarzynski & Olano
(JCGT 2020, "Hash Functions for GPU Rendering") and the counter ``k`` a Python int
(:class:`CounterRNG`) or a per-lane ``UInt32`` array (:func:`uniform_at`, the form the
walks carry through ``dr.while_loop``).  Everything is a pure function of ``(key, k)``: no state is carried between lanes or calls, so the
generator is usable inside symbolic Mitsuba calls and symbolic loops.
"""
from __future__ import annotations

from typing import Any

import drjit as dr

__all__ = ["pcg_hash", "hash_floats", "CounterRNG", "uniform_at", "key_from_samples", "key_from_directions"]

#: A Dr.Jit array (any backend and precision, with or without AD) or a Python float.
_Array = Any

_M32 = 0xFFFFFFFF


def _pcg_hash_py(v: int) -> int:
    state = (v * 747796405 + 2891336453) & _M32
    word = (((state >> ((state >> 28) + 4)) ^ state) * 277803737) & _M32
    return ((word >> 22) ^ word) & _M32


def pcg_hash(v):
    """PCG-RXS-M-XS hash of a ``UInt32`` array (or a Python int)."""
    if isinstance(v, int):
        return _pcg_hash_py(v)
    t = type(v)
    state = v * t(747796405) + t(2891336453)
    word = ((state >> ((state >> 28) + t(4))) ^ state) * t(277803737)
    return (word >> 22) ^ word


def _uint_t(t):
    return dr.uint32_array_t(t)


def _bits32(x):
    """The 32 bits of a float array (float64 is first rounded to float32)."""
    t = type(x)
    f32 = dr.float32_array_t(t)
    x = dr.detach(x)
    if t is not f32:
        x = f32(x)
    return dr.reinterpret_array(dr.uint32_array_t(f32), x)


def hash_floats(*values, seed: int = 0):
    """A ``UInt32`` key from the bit patterns of float arrays (detached)."""
    key = None
    h = _pcg_hash_py(seed)
    for v in values:
        b = _bits32(v)
        key = pcg_hash(b ^ type(b)(h)) if key is None else pcg_hash(b ^ key)
        h = _pcg_hash_py(h)
    return key


class CounterRNG:
    """Uniform numbers ``u_k ∈ [0, 1)`` as a pure function of ``(key, k)``.

    ``opaque=True`` makes the counter constants kernel parameters, so that the
    kernels of successive draws are identical (wavefront evaluation).
    ``next(t)`` returns the next float of type ``t`` (24 random mantissa bits,
    so that ``1 − u`` is never 0) and advances the Python-side counter.
    """

    def __init__(self, key, offset: int = 0, *, opaque: bool = False):
        self.key = key
        self.counter = offset
        self.opaque = opaque

    def next(self, t):
        c = _pcg_hash_py((self.counter + 0x9E3779B9) & _M32)
        self.counter += 1
        k = self.key
        cv = dr.opaque(type(k), c) if self.opaque else type(k)(c)
        bits = pcg_hash(pcg_hash(k ^ cv))
        f32 = dr.float32_array_t(t) if t is not float else None
        u = f32(bits >> 8) * (1.0 / 16777216.0)
        return u if t is f32 else t(u)

    def next2(self, t):
        return self.next(t), self.next(t)


def uniform_at(key, counter, t):
    """``u`` of :class:`CounterRNG` for a per-lane ``UInt32`` ``counter`` array.

    ``uniform_at(key, UInt32(k), t)`` equals the ``k``-th draw of
    ``CounterRNG(key)``: usable as loop state inside ``dr.while_loop``.
    Returns ``(u, counter + 1)``.
    """
    u_t = type(key)
    c = pcg_hash(counter + u_t(0x9E3779B9))
    bits = pcg_hash(pcg_hash(key ^ c))
    f32 = dr.float32_array_t(t)
    u = f32(bits >> 8) * (1.0 / 16777216.0)
    return (u if t is f32 else t(u)), counter + u_t(1)


def key_from_samples(sample1: _Array, sample2: _Array, seed: int = 0) -> _Array:
    """``UInt32`` walk key from Mitsuba's ``sample1`` (Float) and ``sample2`` (Point2f)."""
    return hash_floats(sample1, sample2.x, sample2.y, seed=seed)


def key_from_directions(wi: _Array, wo: _Array, seed: int = 1) -> _Array:
    """``UInt32`` key from the bits of ``(wi, wo)``: deterministic per direction pair."""
    return hash_floats(wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, seed=seed)
