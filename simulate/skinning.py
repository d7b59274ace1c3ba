"""Skinning many frames of one subject at once, as a single matrix product.

With β fixed and no pose correctives, each posed vertex is linear in the 3×4
skinning transforms A_j of the frame: v = Σ_j w_vj A_j [x_v; 1]. Precomputing
Q[v, (j, d)] = w_vj [x_v; 1]_d turns a batch of frames into one GEMM,
Q (V, 4J) @ A (4J, 3T), several times faster than per-vertex blending. A rigid
map applied afterwards (clip world → sensor) and the translation are folded into
the A_j; one more column of Q, 1 − Σ_j w_vj, keeps that exact for weights that
do not sum to one exactly. Models with pose correctives (real SMPL) fall back to
`body.forward`.

With the compiled helper (simulate/_cast.c) the product is written frame-major, so each
frame's vertices are one contiguous block, as the ray caster's vertex buffer takes them;
`vertices` still returns (V, T, 3), a transposed view. The helper is used only where it
gives scipy's bits, checked once per body model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from motions import lbs
from simulate.compiled import helper
from simulate.memo import ByIdentity

if TYPE_CHECKING:
    import scipy.sparse

_cast = helper("skin")       # None: scipy's product and a copy per frame in the scanner


# Facts about a body's arrays, by the array: every skinner of a run shares one body, and
# scanning its (V, 3, 207) pose correctives took 5 ms of each skinner, the compiled-product
# check 5 ms more.
_HAS_CORRECTIVES: ByIdentity[bool] = ByIdentity(8)      # by posedirs
_COMPILED_MATCHES: ByIdentity[bool] = ByIdentity(8)     # by weights
_WEIGHT_PATTERNS: ByIdentity[tuple | None] = ByIdentity(8)     # by weights (_weight_pattern)


def blend_with_residual(weights: np.ndarray, points: np.ndarray,
                        dtype: npt.DTypeLike = np.float32) -> scipy.sparse.csr_matrix:
    """CSR (V, 4J + 1): lbs.blend_matrix(weights, points) and the residual column
    1 - sum_j w_vj, the nonzero entries of both in `dtype`.

    Built from the nonzero weights alone: going through the dense (V, 4J) product, as
    blend_matrix does, took 20 of a skinner's 27 ms, and each worker makes one skinner per
    subject. The entries, their order and so the product's bits are the same.
    """
    import scipy.sparse

    V, J = weights.shape
    rows, joints = np.nonzero(weights)
    hom = np.concatenate([points, np.ones((V, 1))], axis=1)
    values = (weights[rows, joints][:, None] * hom[rows]).ravel()
    cols = (4 * joints[:, None] + np.arange(4)).ravel()
    rows = np.repeat(rows, 4)
    # A zero coordinate gives a zero product, which a dense-to-sparse conversion drops.
    nz = values != 0.0
    residual = 1.0 - weights.sum(axis=1)
    r_rows = np.flatnonzero(residual)
    rows = np.concatenate([rows[nz], r_rows])
    order = np.argsort(rows, kind="stable")     # each row's blend entries, then its residual
    cols = np.concatenate([cols[nz], np.full(len(r_rows), 4 * J)])[order]
    values = np.concatenate([values[nz], residual[r_rows]])[order].astype(dtype)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=V))])
    index = np.int32 if len(values) < 2 ** 31 and 4 * J < 2 ** 31 else np.int64
    return scipy.sparse.csr_matrix((values, cols.astype(index), indptr.astype(index)), shape=(V, 4 * J + 1))


def _weight_pattern(weights: np.ndarray) -> tuple | None:
    """The skinning weights as `FixedShapeSkinner.lowest` bounds heights with (a body's, so
    shared by its subjects): the vertex and weight of each nonzero (vertex, joint) pair, the
    joints used, each pair's joint among them, the (V, used) weights, one probe vertex per joint
    (the one it weighs most) and the largest |1 - sum of a vertex's weights|. None where a
    weight is negative or not finite: the bound assumes weights >= 0."""
    if np.any(weights < 0) or not np.isfinite(weights).all():
        return None
    rows, cols = np.nonzero(weights > 0)      # a few joints per vertex
    used, slot = np.unique(cols, return_inverse=True)
    w_used = np.ascontiguousarray(weights[:, used])
    return (rows, weights[rows, cols], used, slot, w_used, np.unique(np.argmax(w_used, axis=0)),
            float(np.abs(1.0 - weights.sum(axis=1)).max()))


class FixedShapeSkinner:
    """Posed vertices of `body` with shape `betas` for batches of poses."""

    def __init__(self, body, betas: np.ndarray | None = None, dtype=np.float32):
        self.body = body
        self.betas = np.zeros(body.num_betas) if betas is None else np.asarray(betas, dtype=np.float64)
        d = body.data
        self.num_vertices = d.num_vertices
        self.exact = _HAS_CORRECTIVES.get(d.posedirs, lambda posedirs: bool(np.any(posedirs)))
        shaped = lbs.shaped_template(d.v_template, d.shapedirs, np.pad(self.betas, (0, d.num_betas - len(self.betas))))
        self.rest_joints = d.J_regressor @ shaped
        self.parents = d.parents
        self.dtype = dtype
        self.compiled = False
        if not self.exact:
            self.Q = blend_with_residual(d.weights, shaped, dtype)
            self.compiled = self._compiled_matches()
            self._shaped = shaped
        self._reach: tuple | None = None     # _joint_reach(), made on first use

    def _compiled_matches(self) -> bool:
        """Whether the compiled product gives scipy's bits here (a compiler that fuses the
        multiply-add would not): datasets must not depend on which path ran. Checked once
        per body: the products of its subjects differ in their values only, not in the
        order of the operations."""
        if _cast is None or self.dtype != np.float32 or self.Q.indices.dtype != np.int32:
            return False
        return _COMPILED_MATCHES.get(self.body.data.weights, lambda _: self._check_compiled())

    def _check_compiled(self) -> bool:
        gen = np.random.default_rng(0)
        for frames in (1, 16):      # the general loop and the one for the simulator's batch
            M = gen.normal(0.0, 1.0, (self.Q.shape[1], 3 * frames)).astype(np.float32)
            out = np.empty((frames, self.num_vertices, 3), np.float32)
            _cast.skin(self.Q.indptr, self.Q.indices, self.Q.data, M, out)
            if not np.array_equal(out.transpose(1, 0, 2).reshape(self.num_vertices, 3 * frames), self.Q @ M):
                return False
        return True

    def transforms(self, pose: np.ndarray) -> np.ndarray:
        """Skinning transforms A (T, J, 3, 4) = G_j · [I | −J_j]."""
        rot = lbs.pose_to_rotmats(np.asarray(pose, dtype=np.float64).reshape(-1, 72))
        J = np.broadcast_to(self.rest_joints, rot.shape[:2] + (3,))
        J = np.ascontiguousarray(J)
        return lbs.skinning_transforms(lbs.chain_transforms(rot, J, self.parents), J)

    def rotate(self, transforms: np.ndarray, R: np.ndarray | None) -> np.ndarray:
        """The skinning transforms (T, J, 3, 4) with the rigid map's rotation R folded in: what
        `heights`, `lowest` and `vertices` start from (`rotated=`), for callers that ground and
        then skin the same poses: a sequence's 500 took 5 ms, as long as grounding them."""
        R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
        return np.einsum("ab,tjbd->tjad", R, transforms)

    def _placed(self, pose: np.ndarray, trans: np.ndarray, R, t, transforms: np.ndarray | None,
                rotated: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A_j with the translation and the rigid map folded in (T, J, 3, 4), and the shift (T, 3)."""
        trans = np.asarray(trans, dtype=np.float64).reshape(-1, 3)
        R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
        t = np.zeros(3) if t is None else np.asarray(t, dtype=np.float64)
        want = (len(trans), len(self.parents), 3, 4)
        for name, given in (("transforms", transforms), ("rotated", rotated)):
            if given is not None and given.shape != want:
                raise ValueError(f"{name}: expected {want} for the {len(trans)} poses, got {given.shape}")
        if rotated is not None:
            A = rotated.copy()
        else:
            A = self.rotate(self.transforms(pose) if transforms is None else transforms, R)
        shift = trans @ R.T + t
        A[..., 3] += shift[:, None, :]
        return A, shift

    def heights(self, pose: np.ndarray, trans: np.ndarray, axis: np.ndarray, R: np.ndarray | None = None,
                t: np.ndarray | None = None, transforms: np.ndarray | None = None,
                rotated: np.ndarray | None = None) -> np.ndarray:
        """(V, T) coordinates of the mapped vertices along `axis`, at a third of the cost of `vertices`.

        transforms: `self.transforms(pose)` when the caller has them already (the same
        poses are grounded and then skinned; they are a third of the cost of this call);
        rotated: `rotate(transforms, R)`, where the caller has that.
        """
        axis = np.asarray(axis, dtype=np.float64)
        if self.exact:
            return self.vertices(pose, trans, R, t) @ axis.astype(self.dtype)
        A, shift = self._placed(pose, trans, R, t, transforms, rotated)
        return self.Q @ self._height_matrix(A, shift, axis)

    def lowest(self, pose: np.ndarray, trans: np.ndarray, axis: np.ndarray, R: np.ndarray | None = None,
               t: np.ndarray | None = None, transforms: np.ndarray | None = None,
               rotated: np.ndarray | None = None, block: int = 256) -> float:
        """`heights(...).min()`, NaN where any height is NaN: the same float32 value, from the
        vertices that can hold it alone.

        A vertex's height is bounded below from its joints' centres and its distances to
        them; exact heights of one vertex per joint bound the minimum from above, and a
        vertex whose lower bound lies above that cannot hold it, and is skipped (`_candidate_rows`).
        Grounding 500 keyframes of a walking clip, 326 of the free body's 13,718 vertices
        remained: 1.8 ms (given `rotated`) where heights(...).min() took 12.4.
        """
        if self.exact:      # `block` poses at a time: the pose correctives are (T, 207, 3V) work
            pose, trans = np.asarray(pose).reshape(-1, 72), np.asarray(trans).reshape(-1, 3)
            return min(float(self.heights(pose[s:s + block], trans[s:s + block], axis, R, t).min())
                       for s in range(0, len(pose), block))
        A, shift = self._placed(pose, trans, R, t, transforms, rotated)
        M = self._height_matrix(A, shift, np.asarray(axis, dtype=np.float64))
        rows = self._candidate_rows(A, shift, np.asarray(axis, dtype=np.float64), M)
        Q = self.Q if rows is None else self.Q[rows]
        # `block` poses at a time: for every vertex, a (V, T) float32 array of all of them.
        return min(float((Q @ M[:, s:s + block]).min()) for s in range(0, M.shape[1], block))

    def _joint_reach(self) -> tuple | None:
        """What `_candidate_rows` bounds the heights with: the body's `_weight_pattern`, and
        for this shape per joint a centre (the mean of the vertices it weighs) and per vertex
        the weighted distance sum_j w_vj |x_v - c_j|; None where a weight is negative."""
        if self._reach is None:
            pattern = _WEIGHT_PATTERNS.get(self.body.data.weights, _weight_pattern)
            if pattern is None:
                self._reach = (None,)
            else:
                rows, wv, used, slot, w_used, probes, residual = pattern
                mass = np.bincount(slot, wv, minlength=len(used))
                x = self._shaped[rows]
                centres = np.stack([np.bincount(slot, wv * x[:, c], minlength=len(used)) for c in range(3)],
                                   axis=1) / mass[:, None]
                dist = np.sqrt(((x - centres[slot]) ** 2).sum(axis=1))
                spread = np.bincount(rows, wv * dist, minlength=self.num_vertices)
                self._reach = (w_used, centres, used, spread, probes, residual)
        return None if self._reach[0] is None else self._reach

    def _candidate_rows(self, A: np.ndarray, shift: np.ndarray, axis: np.ndarray, M: np.ndarray) -> np.ndarray | None:
        """Rows of Q that can hold the smallest height (None: all of them).

        Vertex v's height at pose t is sum_j w_vj g_j(x_v) + r_v s, g_j the height of joint
        j's rigid map and r_v s the residual column's share. A rigid map moves a point by
        no more along a unit axis than its distance, so g_j(x_v) >= g_j(c_j) - |x_v - c_j|,
        and over every pose the height is at least sum_j w_vj min_t g_j(c_j) - sum_j w_vj
        |x_v - c_j| - |r_v s|. Vertices whose bound exceeds a real vertex's height cannot
        hold the minimum.
        """
        reach = self._joint_reach()
        if reach is None or not np.isfinite(M).all():
            return None
        w, centres, used, spread, probes, residual = reach
        scale = float(np.linalg.norm(axis))
        # The joints' images of their centres along the axis, (T, J), lowest over the poses.
        Au = A[:, used]
        g = np.einsum("c,tjcd,jd->tj", axis, Au[..., :3], centres) + Au[..., 3] @ axis
        bound = w @ g.min(axis=0) - scale * spread
        top = float((self.Q[probes] @ M).min())     # heights of real vertices: the minimum is no higher
        # The float32 product's rounding (~1e-5 m at these magnitudes) and the residual
        # column's share fit in the margin with room to spare.
        margin = 1e-3 + residual * float(np.abs(shift @ axis).max())
        return np.flatnonzero(bound <= top + margin)

    def _height_matrix(self, A: np.ndarray, shift: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """(4J + 1, T) in the skinner's dtype: Q @ it gives the heights along `axis`."""
        T, J = A.shape[:2]
        M = np.empty((J * 4 + 1, T), dtype=self.dtype)
        M[:-1] = np.einsum("c,tjcd->jdt", axis, A).reshape(J * 4, T)
        M[-1] = shift @ axis
        return M

    def vertices(self, pose: np.ndarray, trans: np.ndarray, R: np.ndarray | None = None,
                 t: np.ndarray | None = None, transforms: np.ndarray | None = None,
                 rotated: np.ndarray | None = None) -> np.ndarray:
        """(V, T, 3) vertices of SMPL(pose, β) + trans, mapped by x ↦ R x + t.

        Frame k is `out[:, k]`; with the compiled helper its memory is frame-major, so
        `out[:, k]` is one contiguous block. transforms, rotated: as for `heights`.
        """
        if self.exact:
            R = np.eye(3) if R is None else np.asarray(R, dtype=np.float64)
            t = np.zeros(3) if t is None else np.asarray(t, dtype=np.float64)
            v = self.body.forward(pose, self.betas, trans).vertices @ R.T + t
            return np.ascontiguousarray(v.transpose(1, 0, 2)).astype(self.dtype)
        A, shift = self._placed(pose, trans, R, t, transforms, rotated)
        T, J = A.shape[:2]
        M = np.empty((J * 4 + 1, T * 3), dtype=self.dtype)     # rows (j, d) then the residual; columns (t, c)
        M[:-1] = A.transpose(1, 3, 0, 2).reshape(J * 4, T * 3)
        M[-1] = shift.ravel()
        if self.compiled:
            out = np.empty((T, self.num_vertices, 3), dtype=self.dtype)
            _cast.skin(self.Q.indptr, self.Q.indices, self.Q.data, M, out)
            return out.transpose(1, 0, 2)
        return (self.Q @ M).reshape(self.num_vertices, T, 3)

