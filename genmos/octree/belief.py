"""Octree belief over one object's location (thesis 3D-MOS "Octree Belief").

Stored as a full level pyramid of float64 arrays: ``levels[0]`` is the
(S, S, S) grid of ground values V(g), ``levels[l]`` the 2x2x2 sum-pooling of
``levels[l-1]`` and ``levels[L]`` (L = log2 S) the (1, 1, 1) root, whose value
is the normalizer. P(object in node g at level l) = V(g) / V(root).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from genmos.errors import InvalidInputError
from genmos.octree._checks import check_keys, is_power_of_two

_LOG2_HI = 500  # keep the root in [2^-500, 2^500]
_MAX_FACTOR = 2.0**900
_MAGIC = b"GMOB"
_VERSION = 1
# child order (di, dj, dk) of the 8 children in sampling
_OFFSETS = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


def _pool(a: np.ndarray) -> np.ndarray:
    """2x2x2 sum-pooling: pairs added along i, then j, then k (the order ``_child_sums`` repeats)."""
    b = a[0::2] + a[1::2]
    b = b[:, 0::2] + b[:, 1::2]
    return b[:, :, 0::2] + b[:, :, 1::2]


def _unique(x: np.ndarray) -> np.ndarray:
    """Sorted unique values (sort + diff; faster than np.unique for small int arrays)."""
    s = np.sort(x)
    keep = np.empty(s.shape, dtype=bool)
    keep[:1] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


class OctreeBelief:
    """Exact octree belief of one object over an S^3 grid (S a power of two, 2..256).

    Default values: 1 per ground cell in G* (``region_mask``; all cells when
    None), 0 outside, so the initial belief is uniform over G*. Each parent
    equals the sum of its 8 children exactly (recomputed from the children,
    never incrementally adjusted, so there is no drift).

    Values are only defined up to a common scale: whenever the root leaves
    [2^-500, 2^500] the whole pyramid is multiplied by a power of two (exact),
    so repeated updates with alpha = 1e5 or beta = 0 neither overflow nor
    underflow. ``normalizer`` is the stored root (= sum of stored ground
    values); ``log_normalizer`` includes the scale. (A single cell whose
    probability drops below about 1e-170 may still round to 0.)
    """

    def __init__(
        self, size: int, region_mask: np.ndarray | None = None, values: np.ndarray | None = None
    ):
        if not is_power_of_two(size) or not (2 <= size <= 256):
            raise InvalidInputError(f"belief size must be a power of two in 2..256, got {size}")
        S = int(size)
        if values is None:
            if region_mask is None:
                values = np.ones((S, S, S))
            else:
                m = np.asarray(region_mask)
                if m.shape != (S, S, S) or m.dtype != bool:
                    raise InvalidInputError(
                        f"region_mask must be a bool ({S}, {S}, {S}) array, got {m.dtype} {m.shape}"
                    )
                values = m.astype(np.float64)
        else:
            values = np.array(values, dtype=np.float64)
            if values.shape != (S, S, S):
                raise InvalidInputError(
                    f"values must have shape ({S}, {S}, {S}), got {values.shape}"
                )
            if not np.all(np.isfinite(values)) or values.min() < 0:
                raise InvalidInputError("values must be finite and >= 0")
            if region_mask is not None:
                values[~np.asarray(region_mask, dtype=bool)] = 0.0
        self.size = S
        self.max_level = S.bit_length() - 1
        self._log2_scale = 0
        self.levels: list[np.ndarray] = [values]
        for _ in range(self.max_level):
            self.levels.append(_pool(self.levels[-1]))
        if not self.levels[-1][0, 0, 0] > 0:
            raise InvalidInputError(
                "belief has zero total mass (empty region mask or all-zero values)"
            )
        self._rescale()

    @classmethod
    def _from_valid(cls, values: np.ndarray) -> OctreeBelief:
        """Belief over ``values`` (owned, already finite, >= 0, (S, S, S) float64) without re-validation."""
        b = object.__new__(cls)
        b.size = values.shape[0]
        b.max_level = b.size.bit_length() - 1
        b._log2_scale = 0
        b.levels = [values]
        for _ in range(b.max_level):
            b.levels.append(_pool(b.levels[-1]))
        if not b.levels[-1][0, 0, 0] > 0:
            raise InvalidInputError("belief has zero total mass (empty region or all-zero prior)")
        b._rescale()
        return b

    # --- queries --------------------------------------------------------------
    @property
    def normalizer(self) -> float:
        """Root value = sum of the stored ground values (scale-relative, see class doc)."""
        return float(self.levels[-1][0, 0, 0])

    @property
    def log_normalizer(self) -> float:
        """Natural log of the unscaled total mass."""
        return float(np.log(self.normalizer) + self._log2_scale * np.log(2.0))

    def level_size(self, level: int) -> int:
        self._check_level(level)
        return self.size >> level

    def values(self, level: int = 0) -> np.ndarray:
        """Read-only view of the stored (unnormalized) values of ``level``."""
        self._check_level(level)
        v = self.levels[level].view()
        v.setflags(write=False)
        return v

    def prob(self, keys, level: int = 0) -> np.ndarray:
        """(N,) P(object in node) for (N, 3) integer keys at ``level``; InvalidKeyError if out of range."""
        self._check_level(level)
        k = check_keys(keys, self.size >> level)
        return self.levels[level][k[:, 0], k[:, 1], k[:, 2]] / self.normalizer

    def prob_grid(self, level: int = 0) -> np.ndarray:
        """Dense (s, s, s) array of node probabilities at ``level`` (a new array, sums to 1)."""
        self._check_level(level)
        return self.levels[level] / self.normalizer

    def top_k(self, k: int, level: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(keys (m, 3), probs (m,)) of the m = min(k, #nonzero) most probable nodes, descending.

        Ties are broken by the lower linear index (deterministic).
        """
        self._check_level(level)
        if not isinstance(k, (int, np.integer)) or k < 0:
            raise InvalidInputError(f"k must be an integer >= 0, got {k}")
        flat = self.levels[level].ravel()
        nz = np.flatnonzero(flat)
        if k < nz.size:
            if k == 0:
                nz = nz[:0]
            else:  # all above the k-th largest value, then the lowest-index cells equal to it
                v = flat[nz]
                kth = -np.partition(-v, k - 1)[k - 1]
                above = nz[v > kth]
                nz = np.concatenate([above, nz[v == kth][: k - above.size]])
        order = np.lexsort((nz, -flat[nz]))
        return self._export(nz[order], level)

    def above(self, threshold: float, level: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(keys (m, 3), probs (m,)) of the nodes with 0 < prob >= threshold, descending."""
        self._check_level(level)
        if not np.isfinite(threshold):
            raise InvalidInputError(f"threshold must be finite, got {threshold}")
        flat = self.levels[level].ravel()
        idx = np.flatnonzero((flat >= threshold * self.normalizer) & (flat > 0))
        order = np.lexsort((idx, -flat[idx]))
        return self._export(idx[order], level)

    def _export(self, lin: np.ndarray, level: int) -> tuple[np.ndarray, np.ndarray]:
        s = self.size >> level
        keys = np.stack(np.unravel_index(lin, (s, s, s)), axis=1).astype(np.int64)
        return keys, self.levels[level].ravel()[lin] / self.normalizer

    # --- sampling -------------------------------------------------------------
    def sample(self, n: int, level: int = 0, rng: np.random.Generator | None = None) -> np.ndarray:
        """(n, 3) int64 keys drawn i.i.d. from P(node) at ``level``, exactly.

        Top-down descent from the root, vectorized over the n samples: at each
        level a child is chosen with probability child value / sum of the 8
        children. ``rng`` None = a fresh unseeded Generator.
        """
        self._check_level(level)
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise InvalidInputError(f"n must be an integer >= 0, got {n}")
        rng = np.random.default_rng() if rng is None else rng
        u = rng.random((self.max_level - level, n))
        i, j, k = (np.zeros(n, dtype=np.int64) for _ in range(3))  # current node of every sample
        for row, lev in enumerate(range(self.max_level - 1, level - 1, -1)):
            s = self.size >> lev  # size of the child level
            base = ((2 * i) * s + 2 * j) * s + 2 * k
            cum = self.levels[lev].reshape(-1)[
                ((_OFFSETS[:, 0] * s + _OFFSETS[:, 1]) * s + _OFFSETS[:, 2])[:, None] + base
            ]
            for r in range(1, 8):  # (8, n) running sums over the children
                cum[r] += cum[r - 1]
            c = np.count_nonzero(cum <= u[row] * cum[7], axis=0)
            over = c > 7  # u * total rounded up to total: take the last child with mass
            if over.any():
                c[over] = 7 - np.argmax(
                    np.diff(cum[:, over], axis=0, prepend=0.0)[::-1] > 0, axis=0
                )
            i, j, k = 2 * i + (c >> 2), 2 * j + ((c >> 1) & 1), 2 * k + (c & 1)
        keys = np.stack([i, j, k], axis=1)
        return keys

    # --- update ---------------------------------------------------------------
    def update(self, keys, factors) -> None:
        """Multiply ground values V(g) by ``factors`` at ground ``keys``: V(g) <- V(g) * f(g).

        ``keys`` (N, 3) integers in [0, S); ``factors`` (N,) or a scalar, finite,
        in [0, 2^900]. A key listed twice is multiplied once per occurrence
        (deterministic). Parents along the touched paths are recomputed from
        their children, so every node stays the exact sum of its children.

        Raises InvalidKeyError / InvalidInputError before changing anything,
        and InvalidInputError (belief unchanged) if the update would zero the
        total mass.
        """
        k = check_keys(keys, self.size)
        f = np.asarray(factors, dtype=np.float64)
        if f.ndim == 0:
            f = np.full(k.shape[0], float(f))
        if f.shape != (k.shape[0],):
            raise InvalidInputError(
                f"factors must be a scalar or shape ({k.shape[0]},), got {f.shape}"
            )
        if f.size == 0:
            return
        if not np.all(np.isfinite(f)) or f.min() < 0 or f.max() > _MAX_FACTOR:
            raise InvalidInputError("factors must be finite and in [0, 2^900]")
        S = self.size
        kt = np.ascontiguousarray(k.T)  # (3, N): per-axis reductions are much faster contiguous
        lin = (kt[0] * S + kt[1]) * S + kt[2]
        fmax = float(f.max())
        force = fmax > 1.0 and self.normalizer * fmax > 2.0 ** (2 * _LOG2_HI)
        if not force and self.normalizer < 1.0:
            # small factors on a small root could underflow to 0 (a valid update rejected as
            # "zero mass"): bring the root to [1, 2) first, as for large factors
            pos = f[f > 0]
            force = bool(pos.size) and self.normalizer * float(pos.min()) < 2.0 ** (-2 * _LOG2_HI)
        backup = None
        if force:  # rare: keep the exact pre-update pyramid in case the update is rejected
            backup = (self._log2_scale, [a.copy() for a in self.levels])
            self._rescale(force=True)
        ground = self.levels[0].reshape(-1)  # a view: levels are C-contiguous
        # saved: what to restore if the mass would vanish (duplicate keys share one old value)
        saved: list = [(0, lin, ground[lin].copy())]
        np.multiply.at(ground, lin, f)
        lo, hi = kt.min(axis=1), kt.max(axis=1) + 1
        n = k.shape[0]
        for lev in range(1, self.max_level + 1):
            lo, hi = lo >> 1, ((hi - 1) >> 1) + 1
            par = self.levels[lev]
            ext = hi - lo
            if int(ext[0]) * int(ext[1]) * int(ext[2]) <= 8 * n + 64:
                # compact update (e.g. a frustum): re-pool the bounding block of the touched parents
                sl = (slice(lo[0], hi[0]), slice(lo[1], hi[1]), slice(lo[2], hi[2]))
                saved.append((lev, sl, par[sl].copy()))
                par[sl] = _pool(
                    self.levels[lev - 1][
                        2 * lo[0] : 2 * hi[0], 2 * lo[1] : 2 * hi[1], 2 * lo[2] : 2 * hi[2]
                    ]
                )
            else:
                # scattered keys: re-sum the 8 children of each touched parent
                s = S >> lev
                pk = k >> lev
                plin = _unique((pk[:, 0] * s + pk[:, 1]) * s + pk[:, 2])
                pk = np.stack(np.unravel_index(plin, (s, s, s)), axis=1)
                flat = par.reshape(-1)
                saved.append((lev, plin, flat[plin].copy()))
                flat[plin] = self._child_sums(lev, pk)
        if not self.normalizer > 0 and backup is not None:
            self._log2_scale, self.levels = backup
            raise InvalidInputError(
                "update would make the total belief mass zero; belief left unchanged"
            )
        if not self.normalizer > 0:
            for lev, idx, old in reversed(saved):
                if isinstance(idx, tuple):
                    self.levels[lev][idx] = old
                else:
                    self.levels[lev].reshape(-1)[idx] = old
            raise InvalidInputError(
                "update would make the total belief mass zero; belief left unchanged"
            )
        self._rescale()

    def _child_sums(self, lev: int, pk: np.ndarray) -> np.ndarray:
        """Sum of the 8 children (level lev-1) of parents ``pk`` (level lev), bitwise as ``_pool``."""
        c = self.levels[lev - 1]
        i, j, k = (2 * pk).T
        i1, j1, k1 = i + 1, j + 1, k + 1
        y0 = (c[i, j, k] + c[i1, j, k]) + (c[i, j1, k] + c[i1, j1, k])
        y1 = (c[i, j, k1] + c[i1, j, k1]) + (c[i, j1, k1] + c[i1, j1, k1])
        return y0 + y1

    def _rescale(self, force: bool = False) -> None:
        root = self.normalizer
        e = int(np.frexp(root)[1]) - 1  # root = m * 2^e with m in [1, 2)
        if force or abs(e) > _LOG2_HI:
            for a in self.levels:
                np.ldexp(a, -e, out=a)
            self._log2_scale += e

    # --- misc -----------------------------------------------------------------
    def copy(self) -> OctreeBelief:
        """An independent deep copy."""
        other = object.__new__(OctreeBelief)
        other.size, other.max_level, other._log2_scale = self.size, self.max_level, self._log2_scale
        other.levels = [a.copy() for a in self.levels]
        return other

    def to_bytes(self) -> bytes:
        """Compact serialization: header + zlib-compressed float64 ground values (parents are recomputed)."""
        head = _MAGIC + struct.pack("<HHq", _VERSION, self.size, self._log2_scale)
        return head + zlib.compress(self.levels[0].astype("<f8").tobytes(), 1)

    @classmethod
    def from_bytes(cls, data: bytes) -> OctreeBelief:
        """Inverse of :meth:`to_bytes` (bitwise-equal values); InvalidInputError on malformed data."""
        n = len(_MAGIC) + struct.calcsize("<HHq")
        if len(data) < n or data[: len(_MAGIC)] != _MAGIC:
            raise InvalidInputError("not a serialized OctreeBelief")
        version, size, scale = struct.unpack("<HHq", data[len(_MAGIC) : n])
        if version != _VERSION or not is_power_of_two(size) or not (2 <= size <= 256):
            raise InvalidInputError(
                f"unsupported OctreeBelief encoding (version {version}, size {size})"
            )
        try:
            raw = zlib.decompress(data[n:])
        except zlib.error as e:
            raise InvalidInputError(f"corrupt OctreeBelief data: {e}") from None
        if len(raw) != 8 * size**3:
            raise InvalidInputError("corrupt OctreeBelief data: wrong length")
        values = np.frombuffer(raw, dtype="<f8").reshape(size, size, size).astype(np.float64)
        b = cls(size, values=values)
        b._log2_scale += scale
        return b

    def _check_level(self, level: int) -> None:
        if not isinstance(level, (int, np.integer)) or not (0 <= level <= self.max_level):
            raise InvalidInputError(f"level must be an integer in 0..{self.max_level}, got {level}")
