"""Numerics shared by several parts of ilstd (internal).

- :mod:`.arrays`: Dr.Jit type helpers and stable elementary forms;
- :mod:`.fastmath`: float32 bit-split ``log2``/``exp2`` and the functions built on them;
- :mod:`.special`: the incomplete beta function and its continued fractions;
- :mod:`.chebyshev`: Chebyshev fits and Clenshaw evaluation;
- :mod:`.newton`: safeguarded Newton iterations and the implicit-function derivative of roots;
- :mod:`.quadrature`: Gauss–Legendre and Fibonacci-lattice node rules;
- :mod:`.interpolation`: σ nodes equally spaced in log σ and their Catmull-Rom weights;
- :mod:`.reduced_basis`: least-squares projection onto stored snapshots, checked at a few rows.

Nothing is re-exported here: the rooms import the modules by name.
"""

__all__: list[str] = []
