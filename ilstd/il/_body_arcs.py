"""The circles of the polar body rule: the arcs of φ on which its integrand is smooth.

On the circle of unit-roughness slope radius ``r`` the microfacet normal is
``m ∝ (−σu r cos φ, −σv r sin φ, 1)``, so for a direction ``v``

    v·m ∝ c_v − r s_v cos(φ − φ_v),

``(s_v, φ_v)`` the polar form of the stretched tangential part ``(σu v_x, σv v_y)`` and
``c_v = cos θ_v`` (docs/theory/interfaced-lambertian.md#polar-quadrature).

* **Masks.** ``χ⁺(v·m)`` allows the arc ``r s_v cos(φ − φ_v) < c_v``
  (:func:`allowed_arc`): the full circle while ``r s_v ≤ c_v``, else the complement of
  the arc of half-width ``h_v = acos(c_v/(r s_v))`` centred on ``φ_v``.  The allowed set of
  ``i`` and ``o`` is at most two pieces (:func:`allowed_pieces`).
* **V-cavity switches.** The V-cavity ratio ``2 m_z c_v/(v·m) = 2 c_v/(c_v − r s_v cos(φ − φ_v))``
  is below 1 exactly on the arc of the same half-width ``h_v`` centred on ``φ_v + π``, and
  the two ratios are equal where ``c_i (õ·u) = c_o (ĩ·u)``, ``u = (cos φ, sin φ)``: on the
  line ``σu P cos φ + σv Q sin φ = 0``, ``(P, Q)`` the x, y parts of ``c_i o − c_o i``.
  ``min(1, ratio_i, ratio_o)`` has a kink at an end of one ratio's arc where the other ratio
  is not below 1, and where the line crosses the overlap of the two arcs: at most four
  points.  :func:`vcavity_pieces` splits the allowed pieces there, so that each piece gets a
  smooth integrand (a Gauss–Legendre rule over a kink converges only like its node count).

Pieces are ``(start, length)`` pairs of per-lane angles; every piece count is fixed, and
pieces a lane does not need have length 0 or, in :func:`vcavity_pieces`, bisect the longest
piece.  Everything is a branch-free function of the directions and σ (sorted by
compare-exchange networks), so the nodes move smoothly with the parameters.
"""
from __future__ import annotations

import math

import drjit as dr

from .._numerics.arrays import float_t, is_double, tiny

__all__ = ["allowed_arc", "allowed_pieces", "vcavity_pieces", "VCAVITY_PIECES", "wrap", "sort_network"]

#: Pieces of a circle under V-cavity masking: the two allowed pieces split at up to four
#: switch points.
VCAVITY_PIECES = 6

_TWO_PI = 2 * math.pi


def wrap(x):
    """Reduce an angle to [0, 2π)."""
    return x - _TWO_PI * dr.floor(x / _TWO_PI)


def sort_network(values):
    """Sort a short list of arrays per lane (odd–even transposition network of
    compare-exchanges: differentiable, no branches)."""
    v = list(values)
    n = len(v)
    for r in range(n):
        for j in range(r % 2, n - 1, 2):
            v[j], v[j + 1] = dr.minimum(v[j], v[j + 1]), dr.maximum(v[j], v[j + 1])
    return v


def allowed_arc(phi_v, k, c):
    """Arc of φ where ``k cos(φ − φ_v) < c`` (k, c ≥ 0), as (start, length).

    Full circle when ``k ≤ c``; else the complement of the arc of half-width
    ``acos(c/k)`` centred on ``φ_v``.
    """
    t = float_t(k)
    ratio = c / dr.maximum(k, tiny(t))
    # acos' is infinite at 1: clamp just below it (full circles use the select below)
    half = dr.acos(dr.clip(ratio, -1, 1 - (1e-15 if is_double(t) else 1e-7)))
    full = ratio >= 1
    start = dr.select(full, 0.0, wrap(phi_v + half))
    length = dr.select(full, _TWO_PI, _TWO_PI - 2 * half)
    return start, length


def allowed_pieces(arc_i, arc_o):
    """The intersection of the allowed arcs ``arc_i``, ``arc_o`` (``(start, length)``
    each): two pieces, the second of length 0 unless the intersection has two parts.
    A full circle starts where the other arc does, so the pieces are symmetric in i ↔ o."""
    (a0, la), (b0, lb) = arc_i, arc_o
    a0 = dr.select(la >= _TWO_PI, b0, a0)
    b0 = dr.select(lb >= _TWO_PI, a0, b0)
    d = wrap(b0 - a0)
    len1 = dr.maximum(dr.minimum(la, d + lb) - d, 0)
    len2 = dr.maximum(dr.minimum(la, d + lb - _TWO_PI), 0)
    return [(a0 + d, len1), (a0, len2)]


def vcavity_pieces(pieces, arc_i, arc_o, su, sv, wi, wo):
    """The two allowed ``pieces`` split at the switch points of the V-cavity ``min``
    (module docstring) into :data:`VCAVITY_PIECES` pieces.

    ``arc_i``, ``arc_o``: the allowed arcs of ``i`` and ``o`` on this circle; the ratio of
    ``v`` is below 1 on the mirror of its forbidden arc, the arc of length
    ``2π − length_v`` centred on ``φ_v + π``.  The pieces are laid end to end on
    ``u ∈ [0, len1 + len2]``; the switch points inside them and the junction are sorted in
    ``u``, and the slots left over bisect the longest piece."""
    (s1, l1), (s2, l2) = pieces

    def below_one(arc):         # the arc where the ratio is below 1: (start, length, exists)
        start, length = arc     # allowed: from φ_v + h, of length 2π − 2h
        width = _TWO_PI - length
        return wrap(start + math.pi - width), width, length < _TWO_PI

    ai, wi_len, ei = below_one(arc_i)
    ao, wo_len, eo = below_one(arc_o)

    def inside(x, a, length):   # x strictly inside the arc [a, a + length]
        u = wrap(x - a)
        return (u > 0) & (u < length)

    points = [(ai, ei & ~(eo & inside(ai, ao, wo_len))),
              (wrap(ai + wi_len), ei & ~(eo & inside(ai + wi_len, ao, wo_len))),
              (ao, eo & ~(ei & inside(ao, ai, wi_len))),
              (wrap(ao + wo_len), eo & ~(ei & inside(ao + wo_len, ai, wi_len)))]
    ci, co = dr.maximum(wi.z, 0), dr.maximum(wo.z, 0)
    lx, ly = -su * (ci * wo.x - co * wi.x), sv * (ci * wo.y - co * wi.y)
    has_line = lx * lx + ly * ly > tiny(float_t(lx))     # i ∥ o: the ratios are equal everywhere
    line = dr.atan2(dr.select(has_line, lx, 0), dr.select(has_line, ly, 1))
    for e in (line, line + math.pi):
        points.append((wrap(e), has_line & ei & eo & inside(e, ai, wi_len) & inside(e, ao, wo_len)))
    total = l1 + l2
    cuts = [l1 + 0 * total]
    for p, ok in points:
        u1, u2 = wrap(p - s1), wrap(p - s2)
        u = dr.select(u1 < l1, u1, dr.select(u2 < l2, l1 + u2, total))
        cuts.append(dr.select(ok, u, total))
    edges = [0 * total] + sort_network(cuts)[:VCAVITY_PIECES - 1] + [total]
    edges = _bisect_longest(edges, total)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        first = 0.5 * (a + b) < l1
        out.append((dr.select(first, s1 + a, s2 + (a - l1)), b - a))
    return out


def _bisect_longest(edges, total):
    """Sorted ``edges`` on [0, total] whose unused interior slots (at ``total``) are moved,
    one at a time, to the middle of the longest piece."""
    n = len(edges)
    for _ in range(n - 2):
        lo, hi = edges[0], edges[1]
        for a, b in zip(edges[1:-1], edges[2:]):
            longer = b - a > hi - lo
            lo, hi = dr.select(longer, a, lo), dr.select(longer, b, hi)
        spare = edges[n - 2] >= total
        edges[n - 2] = dr.select(spare, 0.5 * (lo + hi), edges[n - 2])
        edges = [edges[0]] + sort_network(edges[1:n - 1]) + [edges[n - 1]]
    return edges
