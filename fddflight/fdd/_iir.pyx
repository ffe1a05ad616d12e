# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False
"""The first-order recursion of :func:`fddflight.fdd.iir.lfilter`, compiled.

scipy's direct form II transposed for ``a[0] == 1`` and one delay ``z``, in its order::

    y[n] = z + b0 * x[n]
    z    = x[n] * b1 - y[n] * a1

in C doubles, built without ``-ffast-math`` and with ``-ffp-contract=off`` (no fused
multiply-add), so every double is scipy's (``tests/test_fdd_iir.py``). Four rows are
stepped together: their chains are independent, and their latencies overlap.
"""

cdef extern from *:
    """
    #ifndef IIR_SOURCE_SHA256
    #define IIR_SOURCE_SHA256 ""
    #endif
    """
    const char* IIR_SOURCE_SHA256

SOURCE_SHA256 = IIR_SOURCE_SHA256.decode()


def first_order_rows(
    const double[:, :] x,
    double b0,
    double b1,
    double a1,
    const double[::1] zi,
    double[:, ::1] y,
    double[::1] zf,
):
    """Filter each row of ``x`` (any strides) into ``y`` from the states ``zi``; final
    states to ``zf``."""
    cdef Py_ssize_t rows = x.shape[0], n = x.shape[1], r = 0, k
    cdef double z0, z1, z2, z3, x0, x1, x2, x3, y0, y1, y2, y3
    if y.shape[0] != rows or y.shape[1] != n or zi.shape[0] != rows or zf.shape[0] != rows:
        raise ValueError(
            f"first_order_rows: x {x.shape[0]}x{x.shape[1]} needs y of that shape and "
            f"{rows} states, got y {y.shape[0]}x{y.shape[1]}, zi {zi.shape[0]}, zf {zf.shape[0]}"
        )
    with nogil:
        while r + 4 <= rows:
            z0 = zi[r]
            z1 = zi[r + 1]
            z2 = zi[r + 2]
            z3 = zi[r + 3]
            for k in range(n):
                x0 = x[r, k]
                x1 = x[r + 1, k]
                x2 = x[r + 2, k]
                x3 = x[r + 3, k]
                y0 = z0 + b0 * x0
                y1 = z1 + b0 * x1
                y2 = z2 + b0 * x2
                y3 = z3 + b0 * x3
                y[r, k] = y0
                y[r + 1, k] = y1
                y[r + 2, k] = y2
                y[r + 3, k] = y3
                z0 = x0 * b1 - y0 * a1
                z1 = x1 * b1 - y1 * a1
                z2 = x2 * b1 - y2 * a1
                z3 = x3 * b1 - y3 * a1
            zf[r] = z0
            zf[r + 1] = z1
            zf[r + 2] = z2
            zf[r + 3] = z3
            r += 4
        while r < rows:
            z0 = zi[r]
            for k in range(n):
                x0 = x[r, k]
                y0 = z0 + b0 * x0
                y[r, k] = y0
                z0 = x0 * b1 - y0 * a1
            zf[r] = z0
            r += 1
