"""Fused CPU loops for the per-path products of :class:`rpp.nn.BiLinear`.

The bilinear layer's products are tiny (``n * r * d_o * d_i`` numbers per path and sample) and
many (nine paths per layer for O(3)-like groups); as separate torch ops, and with every op
differentiated twice in a Hamiltonian network's training step, their dispatch overhead is most of
the step. These three loops do all paths of a layer in one call each (the GEMMs around them stay
torch's). They are a few dozen lines of C, compiled on first use with the system C compiler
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

__all__ = ["available", "products", "products_adjoint_z", "products_adjoint_t"]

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
            subprocess.run([cc, "-O3", "-shared", "-fPIC", "-o", out, src], check=True,
                           capture_output=True, timeout=120)
            tmp_dst = f"{path}.{os.getpid()}.tmp"
            shutil.copyfile(out, tmp_dst)
            os.replace(tmp_dst, path)  # atomic: concurrent builders never see half a library
    lib = ctypes.CDLL(path)
    p, i64 = ctypes.c_void_p, ctypes.c_int64
    for suf in ("f32", "f64"):
        getattr(lib, f"products_{suf}").argtypes = [p, i64, p, i64, p, p, p]
        getattr(lib, f"adjoint_z_{suf}").argtypes = [p, i64, p, i64, p, p, p]
        getattr(lib, f"adjoint_t_{suf}").argtypes = [p, p, i64, p, i64, p, p]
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
