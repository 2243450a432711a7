# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Compiled kernels of :mod:`make3d.core.l1`: a supernodal multifrontal sparse
Cholesky of ``A' diag(d) A + diag(e)`` and the fused vector passes of the
interior-point method.

Private module: :mod:`make3d.core.l1` owns the API and documents the method.
The kernels are Cython, compiled when make3d is installed, with reassociation
and contraction allowed (vectorised sums, fused multiply-adds) but NaN and
infinity semantics kept.  Index arrays derived from the matrix ``A`` are int32
(scipy's own index dtype; ``make3d.core.l1`` checks the sizes), the symbolic
structures computed here int64, values float64; all C-contiguous.
"""

import numpy as np

from libc.math cimport sqrt, fabs
from libc.stdint cimport int32_t, int64_t
from libc.stdlib cimport qsort

#: Pivots below this fraction of their column's diagonal count as zero.
cdef double _PIVOT_TOL = 1e-13
#: Replacement of a zero pivot (its square root is 1e64).
cdef double _HUGE_PIVOT = 1e128


def etree(Py_ssize_t n, const int32_t[::1] a_ptr, const int32_t[::1] a_idx,
          const int32_t[::1] c_ptr, const int32_t[::1] c_idx, const int64_t[::1] inv,
          const int64_t[::1] perm):
    """Elimination tree of ``P'A'AP`` for the column order ``perm`` (``inv`` its inverse).

    ``A`` is given by rows (a_ptr, a_idx) and by columns (c_ptr, c_idx), unpermuted.
    """
    parent_arr = np.full(n, -1, np.int64)
    anc_arr = np.full(n, -1, np.int64)
    cdef int64_t[::1] parent = parent_arr, anc = anc_arr
    cdef Py_ssize_t k, p, q
    cdef int64_t col, r, i, nxt
    with nogil:
        for k in range(n):
            col = perm[k]
            for p in range(c_ptr[col], c_ptr[col + 1]):
                r = c_idx[p]
                for q in range(a_ptr[r], a_ptr[r + 1]):
                    i = inv[a_idx[q]]
                    while i != -1 and i < k:
                        nxt = anc[i]
                        anc[i] = k
                        if nxt == -1:
                            parent[i] = k
                        i = nxt
    return parent_arr


cdef void _children(const int64_t[::1] parent, int64_t[::1] head, int64_t[::1] nxt) noexcept nogil:
    """Children of each node of an elimination tree as linked lists, in increasing order.

    ``head[p]`` is the first child of ``p`` and ``nxt[c]`` the next sibling of
    ``c`` (-1 ends a list).
    """
    cdef Py_ssize_t n = parent.shape[0], j
    cdef int64_t p
    for j in range(n):
        head[j] = -1
        nxt[j] = -1
    for j in range(n - 1, -1, -1):
        p = parent[j]
        if p != -1:
            nxt[j] = head[p]
            head[p] = j


def postorder(const int64_t[::1] parent):
    """Postorder of the forest ``parent`` (children in increasing order)."""
    cdef Py_ssize_t n = parent.shape[0], j, k = 0, top
    head_arr = np.empty(n, np.int64)
    nxt_arr = np.empty(n, np.int64)
    post_arr = np.empty(n, np.int64)
    stack_arr = np.empty(n, np.int64)
    cdef int64_t[::1] head = head_arr, nxt = nxt_arr, post = post_arr, stack = stack_arr
    cdef int64_t p, i
    with nogil:
        _children(parent, head, nxt)
        for j in range(n):
            if parent[j] != -1:
                continue
            top = 0
            stack[0] = j
            while top >= 0:
                p = stack[top]
                i = head[p]
                if i == -1:
                    top -= 1
                    post[k] = p
                    k += 1
                else:
                    head[p] = nxt[i]
                    top += 1
                    stack[top] = i
    return post_arr


cdef inline int64_t _push(int64_t[::1] li, int64_t[::1] mark, int64_t at, int64_t i,
                          int64_t j) noexcept nogil:
    """Append row ``i`` to column ``j``'s structure at ``li[at]`` unless it is there; 1 if added."""
    if mark[i] == j:
        return 0
    mark[i] = j
    li[at] = i
    return 1


def col_structure(Py_ssize_t n, const int32_t[::1] ap_ptr, const int32_t[::1] ap_idx,
                  const int32_t[::1] at_ptr, const int32_t[::1] at_idx,
                  const int32_t[::1] at_pos, const int64_t[::1] parent):
    """Row indices of every column of L, struct(j) = {j} + A_j + children's, the
    diagonal first and the rest unsorted.  Returns ``(lp, li)``."""
    head_arr = np.empty(n, np.int64)
    nxt_arr = np.empty(n, np.int64)
    cdef int64_t[::1] head = head_arr, nxt = nxt_arr
    _children(parent, head, nxt)
    li_arr = np.empty(max(16, 2 * ap_idx.shape[0] + n), np.int64)
    lp_arr = np.zeros(n + 1, np.int64)
    mark_arr = np.full(n, -1, np.int64)
    cdef int64_t[::1] li = li_arr, lp = lp_arr, mark = mark_arr
    cdef Py_ssize_t j, p, q
    cdef int64_t pos, cnt, r, i, c
    for j in range(n):
        pos = lp[j]
        if pos + (n - j) > li.shape[0]:
            grown = np.empty(max(2 * li.shape[0], pos + n - j), np.int64)
            grown[:pos] = li_arr[:pos]
            li_arr = grown
            li = li_arr
        with nogil:
            li[pos] = j
            mark[j] = j
            cnt = 1
            for p in range(at_ptr[j], at_ptr[j + 1]):
                r = at_idx[p]
                for q in range(at_pos[p] + 1, ap_ptr[r + 1]):
                    cnt += _push(li, mark, pos + cnt, ap_idx[q], j)
            c = head[j]
            while c != -1:
                for p in range(lp[c] + 1, lp[c + 1]):
                    cnt += _push(li, mark, pos + cnt, li[p], j)
                c = nxt[c]
            lp[j + 1] = pos + cnt
    return lp_arr, li_arr[:lp[n]].copy()


cdef int _cmp_int64(const void* a, const void* b) noexcept nogil:
    cdef int64_t x = (<const int64_t*>a)[0], y = (<const int64_t*>b)[0]
    return (x > y) - (x < y)


def supernodes(Py_ssize_t n, const int64_t[::1] parent, const int64_t[::1] lp,
               const int64_t[::1] li, bint relax):
    """Supernodes (fundamental ones, amalgamated when ``relax``), their row
    structures, tree, storage offsets and the front and stack sizes.

    Returns ``(sn_start, rp, rows, relpos, loff, chp, ch, stack_max, front_max)``.
    """
    cnt_arr = np.empty(n, np.int64)
    nch_arr = np.zeros(n, np.int64)
    fs_arr = np.empty(n + 1, np.int64)
    cdef int64_t[::1] cnt = cnt_arr, nch = nch_arr, fs = fs_arr
    cdef Py_ssize_t j, q, s, a, t
    cdef int64_t nfund = 0, S = 0, true_nz = 0, f_q, l_q, nz_q, g_f, nc, nf, stored, f, tp
    cdef int64_t last, top, stack_max, front_max, c, nu, p
    cdef double z
    cdef bint merge
    for j in range(n):
        cnt[j] = lp[j + 1] - lp[j]
        if parent[j] >= 0:
            nch[parent[j]] += 1
    # Fundamental supernodes: chains j -> j + 1 with nested structures.
    for j in range(n):
        if j == 0 or not (parent[j - 1] == j and cnt[j - 1] == cnt[j] + 1 and nch[j] == 1):
            fs[nfund] = j
            nfund += 1
    fs[nfund] = n
    # Relaxed amalgamation: merge a supernode into its parent when it is the
    # parent's last child and few explicit zeros result (CHOLMOD's rule).
    starts_arr = np.empty(nfund + 1, np.int64)
    tops_arr = np.empty(max(nfund, 1), np.int64)     # first column of the top fundamental
    cdef int64_t[::1] starts = starts_arr, tops = tops_arr
    for q in range(nfund):
        f_q = fs[q]
        l_q = fs[q + 1]
        nz_q = 0
        for j in range(f_q, l_q):
            nz_q += cnt[j]
        merge = False
        if relax and S > 0 and parent[f_q - 1] == f_q:
            g_f = starts[S - 1]
            nc = l_q - g_f
            nf = (f_q - g_f) + cnt[f_q]
            stored = nc * nf - nc * (nc - 1) // 2
            z = <double>(stored - true_nz - nz_q) / <double>stored
            merge = (nc <= 4 or (nc <= 16 and z < 0.5) or (nc <= 48 and z < 0.1)
                     or z < 0.05)
        if merge:
            tops[S - 1] = f_q
            true_nz += nz_q
        else:
            starts[S] = f_q
            tops[S] = f_q
            S += 1
            true_nz = nz_q
    sn_arr = starts_arr[:S + 1].copy()
    cdef int64_t[::1] sn_start = sn_arr
    sn_start[S] = n
    col2sn_arr = np.empty(n, np.int64)
    snp_arr = np.full(S, -1, np.int64)
    rp_arr = np.zeros(S + 1, np.int64)
    loff_arr = np.zeros(S + 1, np.int64)
    cdef int64_t[::1] col2sn = col2sn_arr, sn_parent = snp_arr, rp = rp_arr, loff = loff_arr
    for s in range(S):
        for j in range(sn_start[s], sn_start[s + 1]):
            col2sn[j] = s
    for s in range(S):
        last = sn_start[s + 1] - 1
        if parent[last] >= 0:
            sn_parent[s] = col2sn[parent[last]]
        nf = (tops[s] - sn_start[s]) + cnt[tops[s]]
        rp[s + 1] = rp[s] + nf
        loff[s + 1] = loff[s] + nf * (sn_start[s + 1] - sn_start[s])
    rows_arr = np.empty(rp[S], np.int64)
    cdef int64_t[::1] rows = rows_arr
    for s in range(S):
        f = sn_start[s]
        tp = tops[s]
        for j in range(f, tp):
            rows[rp[s] + j - f] = j
        for j in range(lp[tp + 1] - lp[tp]):
            rows[rp[s] + tp - f + j] = li[lp[tp] + j]
        if rp[s + 1] - (rp[s] + tp - f) > 1:
            qsort(&rows[rp[s] + tp - f], rp[s + 1] - (rp[s] + tp - f), sizeof(int64_t),
                  _cmp_int64)
    chp_arr = np.zeros(S + 1, np.int64)
    cdef int64_t[::1] chp = chp_arr
    for s in range(S):
        if sn_parent[s] >= 0:
            chp[sn_parent[s] + 1] += 1
    for s in range(S):
        chp[s + 1] += chp[s]
    fill_arr = chp_arr[:S].copy()
    ch_arr = np.empty(max(chp[S], 1), np.int64)
    cdef int64_t[::1] fill = fill_arr, ch = ch_arr
    for s in range(S):
        p = sn_parent[s]
        if p >= 0:
            ch[fill[p]] = s
            fill[p] += 1
    top = 0
    stack_max = 1
    front_max = 1
    for s in range(S):
        for t in range(chp[s], chp[s + 1]):
            c = ch[t]
            nu = (rp[c + 1] - rp[c]) - (sn_start[c + 1] - sn_start[c])
            top -= nu * nu
        nu = (rp[s + 1] - rp[s]) - (sn_start[s + 1] - sn_start[s])
        top += nu * nu
        stack_max = max(stack_max, top)
        front_max = max(front_max, rp[s + 1] - rp[s])
    # Position of each update-matrix row of a child in its parent's front.
    relpos_arr = np.zeros(rp[S], np.int64)
    rel_arr = np.zeros(n, np.int64)
    cdef int64_t[::1] relpos = relpos_arr, rel = rel_arr
    for s in range(S):
        for a in range(rp[s + 1] - rp[s]):
            rel[rows[rp[s] + a]] = a
        for t in range(chp[s], chp[s + 1]):
            c = ch[t]
            for q in range(rp[c] + sn_start[c + 1] - sn_start[c], rp[c + 1]):
                relpos[q] = rel[rows[q]]
    return (sn_arr, rp_arr, rows_arr, relpos_arr, loff_arr, chp_arr, ch_arr,
            int(stack_max), int(front_max))


def chol_numeric(const int64_t[::1] sn_start, const int64_t[::1] rp, const int64_t[::1] rows,
                 const int64_t[::1] relpos, const int64_t[::1] loff, const int64_t[::1] chp,
                 const int64_t[::1] ch, const int32_t[::1] ap_ptr, const int32_t[::1] ap_idx,
                 const double[::1] ap_val, const int32_t[::1] at_ptr,
                 const int32_t[::1] at_idx, const int32_t[::1] at_pos, const double[::1] d,
                 const double[::1] e, double[::1] lx, double[::1] stack, double[::1] front,
                 int64_t[::1] rel):
    """Numeric factorisation into ``lx``; returns the number of zero pivots replaced."""
    cdef Py_ssize_t S = sn_start.shape[0] - 1, s, a, b, j, jj, p, q, t, k, i
    cdef int64_t top = 0, ndrop = 0, f, nc, r0, nf, nb, q0, r, c, rc0, nu, base, ua, ra
    cdef double diag, coef, ref, dk, acc
    cdef double* F
    cdef double* ls
    cdef double* U
    cdef double* L21
    cdef double* Fr
    with nogil:
        for s in range(S):
            f = sn_start[s]
            nc = sn_start[s + 1] - f
            r0 = rp[s]
            nf = rp[s + 1] - r0
            nb = nf - nc
            for a in range(nf):
                rel[rows[r0 + a]] = a
            F = &front[0]
            for a in range(nf):
                for b in range(min(a + 1, nc + a)):
                    F[a * nf + b] = 0.0
            ls = &lx[loff[s]]
            # Columns f..f+nc-1 of A' diag(d) A (lower part) and diag(e).
            for j in range(f, f + nc):
                jj = j - f
                diag = e[j]
                for p in range(at_ptr[j], at_ptr[j + 1]):
                    r = at_idx[p]
                    q0 = at_pos[p]
                    coef = d[r] * ap_val[q0]
                    diag += coef * ap_val[q0]
                    for q in range(q0, ap_ptr[r + 1]):
                        F[rel[ap_idx[q]] * nf + jj] += coef * ap_val[q]
                F[jj * nf + jj] += e[j]
                ls[jj * nc + jj] = diag          # kept for the pivot test below
            # Extend-add the children's update matrices (the top of the stack).
            for t in range(chp[s + 1] - 1, chp[s] - 1, -1):
                c = ch[t]
                rc0 = rp[c] + sn_start[c + 1] - sn_start[c]
                nu = rp[c + 1] - rc0
                base = top - nu * nu
                for a in range(nu):
                    ra = relpos[rc0 + a]
                    ua = base + a * nu
                    Fr = F + ra * nf
                    for b in range(a + 1):
                        Fr[relpos[rc0 + b]] += stack[ua + b]
                top = base
            # Dense Cholesky of the supernode's columns.
            for k in range(nc):
                ref = ls[k * nc + k]
                dk = F[k * nf + k]
                for t in range(k):
                    dk -= ls[k * nc + t] * ls[k * nc + t]
                if not dk > _PIVOT_TOL * ref:
                    dk = _HUGE_PIVOT
                    ndrop += 1
                dk = sqrt(dk)
                for t in range(k + 1, nc):
                    ls[k * nc + t] = 0.0
                ls[k * nc + k] = dk
                for i in range(k + 1, nf):
                    acc = F[i * nf + k]
                    for t in range(k):
                        acc -= ls[i * nc + t] * ls[k * nc + t]
                    ls[i * nc + k] = acc / dk
            # Update matrix F22 - L21 L21' (lower triangle) onto the stack.
            if nb > 0:
                U = &stack[top]
                L21 = ls + nc * nc
                for a in range(nb):
                    for b in range(a + 1):
                        acc = F[(nc + a) * nf + nc + b]
                        for t in range(nc):
                            acc -= L21[a * nc + t] * L21[b * nc + t]
                        U[a * nb + b] = acc
                top += nb * nb
    return int(ndrop)


def chol_solve(const int64_t[::1] sn_start, const int64_t[::1] rp, const int64_t[::1] rows,
               const int64_t[::1] loff, const double[::1] lx, double[::1] x):
    """Solve L L' y = x in place (permuted order)."""
    cdef Py_ssize_t S = sn_start.shape[0] - 1, s, k, t, i
    cdef int64_t f, nc, r0, nf
    cdef double acc, xi
    cdef const double* ls
    with nogil:
        for s in range(S):
            f = sn_start[s]
            nc = sn_start[s + 1] - f
            r0 = rp[s]
            nf = rp[s + 1] - r0
            ls = &lx[loff[s]]
            for k in range(nc):
                acc = x[f + k]
                for t in range(k):
                    acc -= ls[k * nc + t] * x[f + t]
                x[f + k] = acc / ls[k * nc + k]
            for i in range(nc, nf):
                acc = 0.0
                for t in range(nc):
                    acc += ls[i * nc + t] * x[f + t]
                x[rows[r0 + i]] -= acc
        for s in range(S - 1, -1, -1):
            f = sn_start[s]
            nc = sn_start[s + 1] - f
            r0 = rp[s]
            nf = rp[s + 1] - r0
            ls = &lx[loff[s]]
            for i in range(nc, nf):
                xi = x[rows[r0 + i]]
                for t in range(nc):
                    x[f + t] -= ls[i * nc + t] * xi
            for k in range(nc - 1, -1, -1):
                acc = x[f + k]
                for i in range(k + 1, nc):
                    acc -= ls[i * nc + k] * x[f + i]
                x[f + k] = acc / ls[k * nc + k]


# ----------------------------------------------------------------------------- interior point
# See make3d.core.l1 for the LP these passes belong to.


def ipm_residuals(const int32_t[::1] ap_ptr, const int32_t[::1] ap_idx,
                  const double[::1] ap_val, const int32_t[::1] at_ptr,
                  const int32_t[::1] at_idx, const double[::1] at_val, const double[::1] b,
                  const double[::1] w, const double[::1] f, const double[::1] y,
                  const double[::1] x, const double[::1] v, const double[::1] su,
                  const double[::1] z, const double[::1] zeta, const double[::1] g,
                  double[::1] rd, double[::1] rp, double[::1] d, double[::1] iv,
                  double[::1] isu):
    """Residuals, objective values, mu and the scaling d of the current iterate.

    Returns ``(primal, dual, complementarity)`` where ``primal = w'|Ax - b|`` and
    ``dual = b'(v - w) + rp'x`` (a lower bound up to the infeasibility).
    """
    cdef Py_ssize_t m = b.shape[0], n = f.shape[0], k, q, j, p
    cdef bint has_g = g.shape[0] > 0
    cdef double primal = 0.0, dual = 0.0, comp = 0.0, ay, ax, acc
    with nogil:
        for k in range(m):
            ay = 0.0
            ax = 0.0
            if has_g:                                   # x = max(-y, 0)
                for q in range(ap_ptr[k], ap_ptr[k + 1]):
                    ay += ap_val[q] * y[ap_idx[q]]
                    ax += ap_val[q] * x[ap_idx[q]]
            else:                                       # x = -y
                for q in range(ap_ptr[k], ap_ptr[k + 1]):
                    ay += ap_val[q] * y[ap_idx[q]]
                ax = -ay
            rd[k] = -b[k] - ay - z[k] + zeta[k]
            primal += w[k] * fabs(ax - b[k])
            dual += b[k] * (v[k] - w[k])
            comp += v[k] * z[k] + su[k] * zeta[k]
            iv[k] = 1.0 / v[k]
            isu[k] = 1.0 / su[k]
            d[k] = 1.0 / (z[k] * iv[k] + zeta[k] * isu[k])
        for j in range(n):
            acc = f[j]
            for p in range(at_ptr[j], at_ptr[j + 1]):
                acc -= at_val[p] * v[at_idx[p]]
            if has_g:
                acc -= g[j]
            rp[j] = acc
            dual += acc * x[j]
    return primal, dual, comp


def ipm_rhs(const int32_t[::1] at_ptr, const int32_t[::1] at_idx, const double[::1] at_val,
            const double[::1] r1, const double[::1] r2, const double[::1] iv,
            const double[::1] isu, const double[::1] d, const double[::1] rd,
            const double[::1] rp, double[::1] h, double[::1] dh, double[::1] rhs):
    """h = r1/v - r2/su - rd and rhs = rp - A'(d h) (the normal equations' right side)."""
    cdef Py_ssize_t k, j, p
    cdef double hk, acc
    with nogil:
        for k in range(r1.shape[0]):
            hk = r1[k] * iv[k] - r2[k] * isu[k] - rd[k]
            h[k] = hk
            dh[k] = d[k] * hk
        for j in range(rhs.shape[0]):
            acc = rp[j]
            for p in range(at_ptr[j], at_ptr[j + 1]):
                acc -= at_val[p] * dh[at_idx[p]]
            rhs[j] = acc


def ipm_back(const int32_t[::1] ap_ptr, const int32_t[::1] ap_idx, const double[::1] ap_val,
             const double[::1] dy, const double[::1] h, const double[::1] d,
             const double[::1] r1, const double[::1] r2, const double[::1] v,
             const double[::1] su, const double[::1] iv, const double[::1] isu,
             const double[::1] z, const double[::1] zeta, double[::1] dv, double[::1] dz,
             double[::1] dzeta):
    """Recover (dv, dz, dzeta) from dy; returns the largest feasible primal and dual steps."""
    cdef Py_ssize_t k, q
    cdef double a_p = 1.0, a_d = 1.0, acc, dvk, dzk, dek
    with nogil:
        for k in range(v.shape[0]):
            acc = 0.0
            for q in range(ap_ptr[k], ap_ptr[k + 1]):
                acc += ap_val[q] * dy[ap_idx[q]]
            dvk = d[k] * (acc + h[k])
            dzk = (r1[k] - z[k] * dvk) * iv[k]
            dek = (r2[k] + zeta[k] * dvk) * isu[k]
            dv[k] = dvk
            dz[k] = dzk
            dzeta[k] = dek
            if dvk < 0.0:
                a_p = min(a_p, -v[k] / dvk)
            elif dvk > 0.0:
                a_p = min(a_p, su[k] / dvk)
            if dzk < 0.0:
                a_d = min(a_d, -z[k] / dzk)
            if dek < 0.0:
                a_d = min(a_d, -zeta[k] / dek)
    return a_p, a_d


def ipm_products(const double[::1] v, const double[::1] su, const double[::1] z,
                 const double[::1] zeta, const double[::1] dv, const double[::1] dz,
                 const double[::1] dzeta, double a_p, double a_d):
    """Sum of the complementarity products after a trial step."""
    cdef Py_ssize_t k
    cdef double total = 0.0
    with nogil:
        for k in range(v.shape[0]):
            total += ((v[k] + a_p * dv[k]) * (z[k] + a_d * dz[k])
                      + (su[k] - a_p * dv[k]) * (zeta[k] + a_d * dzeta[k]))
    return total


def ipm_corrector_rhs(const double[::1] v, const double[::1] su, const double[::1] z,
                      const double[::1] zeta, const double[::1] dv, const double[::1] dz,
                      const double[::1] dzeta, double target, double[::1] r1, double[::1] r2):
    """Mehrotra's corrector right sides from the affine direction."""
    cdef Py_ssize_t k
    with nogil:
        for k in range(v.shape[0]):
            r1[k] = target - v[k] * z[k] - dv[k] * dz[k]
            r2[k] = target - su[k] * zeta[k] + dv[k] * dzeta[k]


def ipm_update(double a_p, double a_d, double[::1] v, double[::1] su, double[::1] z,
               double[::1] zeta, const double[::1] dv, const double[::1] dz,
               const double[::1] dzeta):
    """Take the step: v, su by a_p, z, zeta by a_d (in place)."""
    cdef Py_ssize_t k
    with nogil:
        for k in range(v.shape[0]):
            v[k] += a_p * dv[k]
            su[k] -= a_p * dv[k]
            z[k] += a_d * dz[k]
            zeta[k] += a_d * dzeta[k]
