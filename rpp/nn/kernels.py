"""Fused CPU loops for the per-path products of :class:`rpp.nn.BiLinear` and its narrow GEMM blocks.

The bilinear layer's products are tiny (``n * r * d_o * d_i`` numbers per path and sample) and
many (nine paths per layer for O(3)-like groups); as separate torch ops, and with every op
differentiated twice in a Hamiltonian network's training step, their dispatch overhead is most of
the step. These three loops do all paths of a layer in one call each. The per-type GEMMs around them
(:class:`rpp.nn.trilinear.BlockMatmul`) run their blocks with a side of at most 8 in one call per slot
(:func:`block_matmul`, with AVX2 + FMA variants picked at run time where the compiler and the CPU have
them), the wider blocks as torch GEMMs. They are a few dozen lines of C, compiled on first use with the system C compiler
(``$CC``, else ``cc``) into the rpp cache directory (``$RPP_CACHE_DIR`` or ``~/.cache/rpp``, next
to the basis cache) and loaded with ctypes: well under a second, once; no torch headers and no
ninja, which a ``torch.utils.cpp_extension`` build would need. Without a compiler, with
``RPP_NO_KERNELS=1``, or for tensors not on the CPU or not float32/float64, :class:`BiLinear` uses
plain torch ops instead (same results up to rounding).

Layouts (all row-major, batch innermost, ``B`` columns): ``x`` ``(F, B)``; for path ``p`` with
metadata ``(n, r, d_o, d_i, t_off, z_row, p_row)``, ``t_pos[t_off + (c*d_o + a)*d_i + e]`` is the
row of ``x`` holding ``M(t_c)[a, e]``; ``z`` rows ``z_row + (c*r + k)*d_i + e``; ``P`` / ``gp`` rows
``p_row + (c*r + k)*d_o + a``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings

import torch

__all__ = ["available", "products", "products_adjoint_z", "products_adjoint_t", "block_matmul"]

_SOURCE = r"""
#include <stdint.h>
#include <string.h>

#define DEFINE(T, SUF)                                                                          \
/* P[p_row + (c r + k) d_o + a] = sum_e x[T(c, a, e)] * z[z_row + (c r + k) d_i + e] */        \
void products_##SUF(const T* x, int64_t B, const int64_t* meta, int64_t npaths,                \
                    const int64_t* t_pos, const T* z, T* P) {                                  \
    for (int64_t p = 0; p < npaths; ++p) {                                                     \
        const int64_t* m = meta + 7 * p;                                                       \
        int64_t n = m[0], r = m[1], d_o = m[2], d_i = m[3];                                    \
        for (int64_t c = 0; c < n; ++c) for (int64_t k = 0; k < r; ++k)                        \
        for (int64_t a = 0; a < d_o; ++a) {                                                    \
            T* out = P + (m[6] + (c * r + k) * d_o + a) * B;                                   \
            memset(out, 0, sizeof(T) * B);                                                     \
            for (int64_t e = 0; e < d_i; ++e) {                                                \
                const T* xr = x + t_pos[m[4] + (c * d_o + a) * d_i + e] * B;                   \
                const T* zr = z + (m[5] + (c * r + k) * d_i + e) * B;                          \
                for (int64_t b = 0; b < B; ++b) out[b] += xr[b] * zr[b];                       \
            }                                                                                  \
        }                                                                                      \
    }                                                                                          \
}                                                                                              \
/* gz[z_row + (c r + k) d_i + e] = sum_a x[T(c, a, e)] * gp[p_row + (c r + k) d_o + a] */      \
void adjoint_z_##SUF(const T* x, int64_t B, const int64_t* meta, int64_t npaths,               \
                     const int64_t* t_pos, const T* gp, T* gz) {                               \
    for (int64_t p = 0; p < npaths; ++p) {                                                     \
        const int64_t* m = meta + 7 * p;                                                       \
        int64_t n = m[0], r = m[1], d_o = m[2], d_i = m[3];                                    \
        for (int64_t c = 0; c < n; ++c) for (int64_t k = 0; k < r; ++k)                        \
        for (int64_t e = 0; e < d_i; ++e) {                                                    \
            T* out = gz + (m[5] + (c * r + k) * d_i + e) * B;                                  \
            memset(out, 0, sizeof(T) * B);                                                     \
            for (int64_t a = 0; a < d_o; ++a) {                                                \
                const T* xr = x + t_pos[m[4] + (c * d_o + a) * d_i + e] * B;                   \
                const T* gr = gp + (m[6] + (c * r + k) * d_o + a) * B;                         \
                for (int64_t b = 0; b < B; ++b) out[b] += xr[b] * gr[b];                       \
            }                                                                                  \
        }                                                                                      \
    }                                                                                          \
}                                                                                              \
/* gx[T(c, a, e)] += sum_k gp[p_row + (c r + k) d_o + a] * z[z_row + (c r + k) d_i + e] */     \
void adjoint_t_##SUF(const T* gp, const T* z, int64_t B, const int64_t* meta, int64_t npaths,  \
                     const int64_t* t_pos, T* gx) {                                            \
    for (int64_t p = 0; p < npaths; ++p) {                                                     \
        const int64_t* m = meta + 7 * p;                                                       \
        int64_t n = m[0], r = m[1], d_o = m[2], d_i = m[3];                                    \
        for (int64_t c = 0; c < n; ++c) for (int64_t a = 0; a < d_o; ++a)                      \
        for (int64_t e = 0; e < d_i; ++e) {                                                    \
            T* out = gx + t_pos[m[4] + (c * d_o + a) * d_i + e] * B;                           \
            for (int64_t k = 0; k < r; ++k) {                                                  \
                const T* gr = gp + (m[6] + (c * r + k) * d_o + a) * B;                         \
                const T* zr = z + (m[5] + (c * r + k) * d_i + e) * B;                          \
                for (int64_t b = 0; b < B; ++b) out[b] += gr[b] * zr[b];                       \
            }                                                                                  \
        }                                                                                      \
    }                                                                                          \
}

DEFINE(float, f32)
DEFINE(double, f64)

/* rpp.nn.trilinear.BlockMatmul's three slots for k stacked maps (strides ws, xs, ... between them;
   rows of B columns, contiguous). Block (off, p, q, d, s, t): W = w[off : off + p q] as (p, q), input
   rows [s, s + q d) as (q, d B), output rows [t, t + p d) as (p, d B). ATTR: a target (AVX2 + FMA) or none */
/* out[b] (=, +=) sum of rows j0 .. j0 + 3 (+ 7) times their coefficients */
#define COMBO4(T, OP, j0)                                                                       \
    {   const T c0 = c[(j0) * cs], c1 = c[((j0) + 1) * cs], c2 = c[((j0) + 2) * cs], c3 = c[((j0) + 3) * cs]; \
        const T *r0 = rows + (j0) * n, *r1 = r0 + n, *r2 = r1 + n, *r3 = r2 + n;               \
        for (int64_t b = 0; b < n; ++b) out[b] OP c0 * r0[b] + c1 * r1[b] + c2 * r2[b] + c3 * r3[b]; }
#define COMBO8(T, OP, j0)                                                                       \
    {   const T c0 = c[(j0) * cs], c1 = c[((j0) + 1) * cs], c2 = c[((j0) + 2) * cs], c3 = c[((j0) + 3) * cs]; \
        const T c4 = c[((j0) + 4) * cs], c5 = c[((j0) + 5) * cs], c6 = c[((j0) + 6) * cs], c7 = c[((j0) + 7) * cs]; \
        const T *r0 = rows + (j0) * n, *r1 = r0 + n, *r2 = r1 + n, *r3 = r2 + n;               \
        const T *r4 = r3 + n, *r5 = r4 + n, *r6 = r5 + n, *r7 = r6 + n;                         \
        for (int64_t b = 0; b < n; ++b)                                                         \
            out[b] OP (c0 * r0[b] + c1 * r1[b] + c2 * r2[b] + c3 * r3[b])                       \
                    + (c4 * r4[b] + c5 * r5[b] + c6 * r6[b] + c7 * r7[b]); }
#define BLOCKS(T, SUF, ATTR)                                                                    \
/* out[b] = sum_j c[j cs] rows[j n + b], j < m */                                                \
static inline ATTR void combo_##SUF(T* out, const T* c, int64_t cs, const T* rows, int64_t n, int64_t m) { \
    int64_t j = 0;                                                                              \
    if (m >= 8) {                                                                               \
        COMBO8(T, =, 0) j = 8;                                                                  \
    } else if (m >= 4) {                                                                        \
        COMBO4(T, =, 0) j = 4;                                                                  \
    } else {                                                                                    \
        memset(out, 0, sizeof(T) * n);                                                          \
    }                                                                                           \
    for (; j + 8 <= m; j += 8) { COMBO8(T, +=, j) }                                             \
    for (; j + 4 <= m; j += 4) { COMBO4(T, +=, j) }                                             \
    for (; j < m; ++j) {                                                                        \
        const T cj = c[j * cs];                                                                 \
        const T* r = rows + j * n;                                                              \
        for (int64_t b = 0; b < n; ++b) out[b] += cj * r[b];                                    \
    }                                                                                           \
}                                                                                               \
/* y = W x per block (transpose 0: src the input x, dst the output y), or gx = W^T g (transpose 1:   \
   src the output gradient g, dst the input gradient gx) */                                     \
ATTR void bm_map_##SUF(const T* w, int64_t ws, const T* src, int64_t ss, T* dst, int64_t ds,    \
                       int64_t k, int64_t B, const int64_t* blocks, int64_t nb, int64_t transpose) { \
    for (int64_t kk = 0; kk < k; ++kk) for (int64_t l = 0; l < nb; ++l) {                       \
        const int64_t* m = blocks + 6 * l;                                                      \
        int64_t p = m[1], q = m[2], n = m[3] * B;                                               \
        const T* W = w + kk * ws + m[0];                                                        \
        const T* S = src + kk * ss + m[transpose ? 5 : 4] * B;                                  \
        T* D = dst + kk * ds + m[transpose ? 4 : 5] * B;                                        \
        if (transpose) for (int64_t j = 0; j < q; ++j) combo_##SUF(D + j * n, W + j, q, S, n, p); \
        else for (int64_t i = 0; i < p; ++i) combo_##SUF(D + i * n, W + i * q, 1, S, n, q);     \
    }                                                                                           \
}                                                                                               \
/* gw = g x^T per block: each entry a dot product over d B columns */                           \
ATTR void bm_w_##SUF(const T* g, int64_t gs, const T* x, int64_t xs, T* gw, int64_t ws,        \
                     int64_t k, int64_t B, const int64_t* blocks, int64_t nb) {                 \
    for (int64_t kk = 0; kk < k; ++kk) for (int64_t l = 0; l < nb; ++l) {                       \
        const int64_t* m = blocks + 6 * l;                                                      \
        int64_t p = m[1], q = m[2], n = m[3] * B;                                               \
        const T* G = g + kk * gs + m[5] * B;                                                    \
        const T* X = x + kk * xs + m[4] * B;                                                    \
        T* W = gw + kk * ws + m[0];                                                             \
        for (int64_t i = 0; i < p; ++i) {                                                       \
            const T* gr = G + i * n;                                                            \
            int64_t j = 0;                                                                      \
            for (; j + 4 <= q; j += 4) { /* four dot products per pass over the row of g */     \
                const T *x0 = X + j * n, *x1 = x0 + n, *x2 = x1 + n, *x3 = x2 + n;              \
                T s0 = 0, s1 = 0, s2 = 0, s3 = 0;                                               \
                _Pragma("omp simd reduction(+:s0,s1,s2,s3)")                                    \
                for (int64_t b = 0; b < n; ++b) {                                               \
                    const T gb = gr[b];                                                         \
                    s0 += gb * x0[b]; s1 += gb * x1[b]; s2 += gb * x2[b]; s3 += gb * x3[b];     \
                }                                                                               \
                W[i * q + j] = s0; W[i * q + j + 1] = s1; W[i * q + j + 2] = s2; W[i * q + j + 3] = s3; \
            }                                                                                   \
            for (; j < q; ++j) {                                                                \
                const T* xr = X + j * n;                                                        \
                T s0 = 0;                                                                       \
                _Pragma("omp simd reduction(+:s0)")                                             \
                for (int64_t b = 0; b < n; ++b) s0 += gr[b] * xr[b];                            \
                W[i * q + j] = s0;                                                              \
            }                                                                                   \
        }                                                                                       \
    }                                                                                           \
}

BLOCKS(float, f32, )
BLOCKS(double, f64, )
#ifdef RPP_AVX2
BLOCKS(float, f32_avx2, __attribute__((target("avx2,fma"))))
BLOCKS(double, f64_avx2, __attribute__((target("avx2,fma"))))
#endif
"""

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None
_failed = False


def _cache_dir() -> str:
    from rpp.reps.cache import get_cache_dir

    return os.path.join(str(get_cache_dir()), "kernels")


def _build() -> ctypes.CDLL:
    # one library per source and platform (a cache directory may be shared by several machines)
    digest = hashlib.sha256(f"{_SOURCE}{sys.platform}{platform.machine()}".encode()).hexdigest()[:16]
    path = os.path.join(_cache_dir(), f"bilinear-{digest}.so")
    if not os.path.exists(path):
        cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise RuntimeError("no C compiler (set $CC)")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            src = os.path.join(tmp, "bilinear.c")
            with open(src, "w") as f:
                f.write(_SOURCE)
            out = os.path.join(tmp, "bilinear.so")
            base = [cc, "-O3", "-shared", "-fPIC", "-o", out, src]
            try:  # with AVX2 + FMA variants of the block products (picked at run time) and vectorised
                # dot products (omp simd), where the compiler has them
                subprocess.run(base + ["-DRPP_AVX2", "-fopenmp-simd"], check=True, capture_output=True, timeout=120)
            except subprocess.CalledProcessError:
                subprocess.run(base, check=True, capture_output=True, timeout=120)
            tmp_dst = f"{path}.{os.getpid()}.tmp"
            shutil.copyfile(out, tmp_dst)
            os.replace(tmp_dst, path)  # atomic: concurrent builders never see half a library
    lib = ctypes.CDLL(path)
    p, i64 = ctypes.c_void_p, ctypes.c_int64
    for suf in ("f32", "f64"):
        getattr(lib, f"products_{suf}").argtypes = [p, i64, p, i64, p, p, p]
        getattr(lib, f"adjoint_z_{suf}").argtypes = [p, i64, p, i64, p, p, p]
        getattr(lib, f"adjoint_t_{suf}").argtypes = [p, p, i64, p, i64, p, p]
    # the AVX2 + FMA block products where both the library and this CPU have them
    variants = ["", "_avx2"] if hasattr(lib, "bm_map_f32_avx2") else [""]
    wide = "_avx2" in variants and torch.backends.cpu.get_cpu_capability() in ("AVX2", "AVX512")
    for suf in ("f32", "f64"):
        for name, extra in (("map", [i64]), ("w", [])):
            for v in variants:
                getattr(lib, f"bm_{name}_{suf}{v}").argtypes = [p, i64, p, i64, p, i64, i64, i64, p, i64] + extra
            setattr(lib, f"block_{name}_{suf}", getattr(lib, f"bm_{name}_{suf}{'_avx2' if wide else ''}"))
    return lib


def _library() -> ctypes.CDLL | None:
    global _lib, _failed
    if _lib is not None or _failed:
        return _lib
    with _lock:
        if _lib is None and not _failed:
            try:
                _lib = _build()
            except Exception as e:  # noqa: BLE001 - any failure means: use the torch ops
                _failed = True
                warnings.warn(f"rpp.nn: fused bilinear kernels unavailable ({type(e).__name__}: {e}); "
                              "using plain torch ops (slower, same results)", stacklevel=3)
    return _lib


def available(*tensors: torch.Tensor) -> bool:
    """True if the fused loops can run on these tensors (CPU, float32/float64, kernels built)."""
    if os.environ.get("RPP_NO_KERNELS"):
        return False
    if any(t.device.type != "cpu" or t.dtype not in (torch.float32, torch.float64) for t in tensors):
        return False
    return _library() is not None


def _suffix(t: torch.Tensor) -> str:
    return "f32" if t.dtype == torch.float32 else "f64"


def _each(a: torch.Tensor) -> list[int]:
    """Data pointers of the ``(rows, B)`` matrices of ``a``: itself, or each of a ``(k, rows, B)`` stack."""
    if a.dim() == 2:
        return [a.data_ptr()]
    step = a.stride(0) * a.element_size()
    return [a.data_ptr() + i * step for i in range(a.shape[0])]


def products(x: torch.Tensor, meta: torch.Tensor, t_pos: torch.Tensor, z: torch.Tensor,
             rows: int) -> torch.Tensor:
    """``P`` ``(rows, B)`` (see the module docstring); ``x`` and ``z`` contiguous. With a leading
    dimension (``x`` ``(k, F, B)``, ``z`` ``(k, rows_z, B)``), the ``k`` products side by side."""
    out = x.new_empty(*x.shape[:-2], rows, x.shape[-1])
    f = getattr(_lib, f"products_{_suffix(x)}")
    for xp, zp, op in zip(_each(x), _each(z), _each(out)):
        f(xp, x.shape[-1], meta.data_ptr(), meta.shape[0], t_pos.data_ptr(), zp, op)
    return out


def products_adjoint_z(x: torch.Tensor, meta: torch.Tensor, t_pos: torch.Tensor, gp: torch.Tensor,
                       rows: int) -> torch.Tensor:
    """``gz`` ``(rows, B)``: the products' gradient with respect to ``z`` (leading dimension: as :func:`products`)."""
    out = x.new_empty(*x.shape[:-2], rows, x.shape[-1])
    f = getattr(_lib, f"adjoint_z_{_suffix(x)}")
    for xp, gpp, op in zip(_each(x), _each(gp), _each(out)):
        f(xp, x.shape[-1], meta.data_ptr(), meta.shape[0], t_pos.data_ptr(), gpp, op)
    return out


def products_adjoint_t(gp: torch.Tensor, z: torch.Tensor, meta: torch.Tensor, t_pos: torch.Tensor,
                       features: int) -> torch.Tensor:
    """``gx`` ``(features, B)``: the products' gradient with respect to ``x`` (through ``t``; leading
    dimension: as :func:`products`)."""
    out = gp.new_zeros(*gp.shape[:-2], features, gp.shape[-1])
    f = getattr(_lib, f"adjoint_t_{_suffix(gp)}")
    for gpp, zp, op in zip(_each(gp), _each(z), _each(out)):
        f(gpp, zp, gp.shape[-1], meta.data_ptr(), meta.shape[0], t_pos.data_ptr(), op)
    return out


def block_matmul(slot: str, blocks: torch.Tensor, a: torch.Tensor, b: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """One slot of :class:`rpp.nn.trilinear.BlockMatmul` for one map or ``k`` stacked ones, written into
    ``out``: ``"out"`` ``y = W x`` (``a`` the weights ``(k, numel)``, ``b`` the input ``(k, in, B)``), ``"b"``
    ``gx = W^T g`` (``a`` the weights, ``b`` the output gradient), ``"a"`` ``gw = g x^T`` (``a`` the output
    gradient, ``b`` the input). ``blocks``: int64 ``(n, 6)`` rows ``(offset, p, q, d, in_start,
    out_start)``; every operand contiguous in its last two dimensions (one map: ``(numel,)`` weights,
    ``(rows, B)`` activations). Rows of ``out`` no block writes are left as they are."""
    f = getattr(_lib, f"block_{'w' if slot == 'a' else 'map'}_{_suffix(out)}")
    extra = () if slot == "a" else (int(slot == "b"),)  # the map or its transpose
    if b.dim() == 3:
        f(a.data_ptr(), a.stride(0), b.data_ptr(), b.stride(0), out.data_ptr(), out.stride(0), b.shape[0],
          b.shape[2], blocks.data_ptr(), blocks.shape[0], *extra)
    else:  # one map: (numel,) weights, (rows, B) activations
        f(a.data_ptr(), 0, b.data_ptr(), 0, out.data_ptr(), 0, 1, b.shape[1], blocks.data_ptr(), blocks.shape[0],
          *extra)
    return out
