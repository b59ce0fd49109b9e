"""Number, vector, matrix and LaTeX formatting shared by the problems' text and reports.

One place for the presentation helpers the four problem reports use (they had one copy each):
:func:`num` for a number or a complex number, :func:`vec` for a vector, :func:`bmatrix` for a
LaTeX ``bmatrix``, :func:`matrix_text` for a matrix on the terminal, :func:`latex` for a SymPy
expression with chosen symbol names, :func:`poly_latex` for a polynomial, highest power first.
"""
from __future__ import annotations

import numpy as np
import sympy as sp

__all__ = ["num", "vec", "bmatrix", "matrix_text", "latex", "poly_latex"]


def num(v, digits=6):
    """A number (or complex ``a + bj``) with ``digits`` significant digits; −0 prints as 0.

    Examples
    --------
    >>> num(3.14159265, 3), num(-0.0), num(1 - 2j, 3), num(2 + 1e-15j)
    ('3.14', '0', '1 - 2j', '2')
    """
    if isinstance(v, (complex, np.complexfloating)):
        if abs(v.imag) < 1e-12 * max(1.0, abs(v.real)):
            return f"{v.real + 0.0:.{digits}g}"
        sign = "+" if v.imag >= 0 else "-"
        return f"{v.real + 0.0:.{digits}g} {sign} {abs(v.imag):.{digits}g}j"
    return f"{float(v) + 0.0:.{digits}g}"


def vec(v, digits=6):
    """``[a, b, c]`` of :func:`num` values.

    >>> vec([1.0, 2.5, -3.0])
    '[1, 2.5, -3]'
    """
    return "[" + ", ".join(num(x, digits) for x in np.ravel(v)) + "]"


def bmatrix(M, digits=4):
    """LaTeX ``bmatrix`` of a numeric matrix (a vector is shown as a column).

    >>> bmatrix([[1, 0], [0.5, -2]])
    '\\\\begin{bmatrix} 1 & 0 \\\\\\\\ 0.5 & -2 \\\\end{bmatrix}'
    """
    M = np.asarray(M)
    if M.ndim == 1:
        M = M[:, None]
    rows = [" & ".join(num(x, digits) for x in row) for row in np.atleast_2d(M)]
    return "\\begin{bmatrix} " + " \\\\ ".join(rows) + " \\end{bmatrix}"


def matrix_text(M, digits=4):
    """A matrix for the terminal: one bracketed row per line, columns aligned."""
    return "\n".join("    [" + ", ".join(f"{v:{digits + 6}.{digits}g}" for v in row) + "]"
                     for row in np.atleast_2d(M))


def latex(expr, names=None):
    """:func:`gnc_sym.symbolic.latex` of an expression (or a string SymPy parses): every symbol as
    :func:`gnc_sym.symbolic.latex_name` writes it (``C_Ddelta_e`` -> :math:`C_{D_{\\delta_{e}}}`),
    ``names`` {Symbol: LaTeX} taking precedence."""
    from gnc_sym.symbolic import latex as _latex

    e = sp.sympify(expr) if isinstance(expr, str) else expr
    return _latex(e, names)


def poly_latex(poly_expr, var="s", names=None, coef_latex=None):
    """LaTeX of a polynomial in ``var``, highest power first, coefficients factored
    (``coef_latex(expr)`` renders a coefficient; :func:`latex` with ``names`` by default).

    >>> poly_latex("s**2 + 2*z*w*s + w**2")
    's^{2} + 2 w z s + w^{2}'
    """
    s_ = sp.Symbol(var)
    P = sp.Poly(sp.sympify(poly_expr), s_)
    terms = []
    for (k,), coef in zip(P.monoms(), P.coeffs()):
        render = coef_latex or (lambda e: latex(e, names))
        c = render(sp.factor(coef)) if coef != 1 else ""
        mono = "" if k == 0 else (var if k == 1 else f"{var}^{{{k}}}")
        terms.append((c + " " + mono).strip() if c else mono)
    return " + ".join(terms).replace("+ -", "- ")
