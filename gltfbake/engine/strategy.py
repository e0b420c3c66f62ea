"""How a bake skins: linear blend skinning (glTF's equation) or dual quaternions (UsdSkel's),
chosen once per bake; the bake hands each primitive's joint matrices and morph weights to it."""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..skin import dqs, kernel
from ..evaluate.transforms import normal_matrices


class Job(NamedTuple):
    """One primitive's frames to skin: ``mats`` its joint matrices, ``joints`` a key shared by
    every primitive of the bake moved by the same ones (the same array), ``nrm`` None where no
    smooth normals are made."""

    pr: Any
    plan: Any
    mats: np.ndarray
    joints: Any
    coef: np.ndarray | None
    pos: np.ndarray
    nrm: np.ndarray | None


class LinearBlend:
    """glTF's skinning: each vertex moved by the weighted sum of its joints' matrices."""

    name = "lbs"
    extra_frame_cost = 0  # bytes per output byte beyond the output itself

    def skin_all(self, bake, jobs: list) -> list:
        """Skin every :class:`Job` of one span of frames: one joint table (rows and normal
        matrices) per set of joint matrices, every primitive's tasks on the pool together.
        Returns each job's finiteness flag (False: the kernel's cheap test tripped)."""
        with_normals = {job.joints for job in jobs if job.nrm is not None and job.plan.kernel.has_normals}
        tables: dict = {}
        for job in jobs:
            if job.joints not in tables:
                normal = normal_matrices(job.mats) if job.joints in with_normals else None
                tables[job.joints] = kernel.JointTable(job.mats, normal, job.plan.kernel.dtype, bake.group_frames)
        return kernel.skin_batch([(job.plan.kernel, tables[job.joints], job.coef, job.pos, job.nrm) for job in jobs],
                                 bake.threads)

    def skin(self, bake, pr, plan, mats, coef, pos, nrm) -> bool:
        """Skin ``pr``'s frames into ``pos`` and ``nrm`` (None: no smooth normals); False if the
        kernel's cheap finiteness test tripped."""
        return kernel.skin_frames(plan.kernel, mats, normal_matrices(mats) if nrm is not None else None, coef, pos,
                                  nrm, threads=bake.threads, group=bake.group_frames)


class DualQuaternion:
    """UsdSkel's dual-quaternion skinning for skinned primitives; rigid ones move linearly (one
    joint: the two agree), as do the vertices of a joint whose matrix reflects."""

    name = "dqs"
    extra_frame_cost = 1  # a reflection's linear fallback is skinned beside the output

    def skin_all(self, bake, jobs: list) -> list:
        """Each job in turn (see :meth:`LinearBlend.skin_all`)."""
        return [self.skin(bake, job.pr, job.plan, job.mats, job.coef, job.pos, job.nrm) for job in jobs]

    def skin(self, bake, pr, plan, mats, coef, pos, nrm) -> bool:
        if not plan.skinned:
            return _LINEAR.skin(bake, pr, plan, mats, coef, pos, nrm)
        finite, fallback = dqs.skin_frames(plan.kernel, mats, coef, pos, nrm, threads=bake.threads,
                                           group=bake.group_frames)
        if fallback and not plan.reflection_warned:
            plan.reflection_warned = True
            bake.asset.doc.warn(f"{pr.key}: a joint matrix has a reflection (negative determinant), which no "
                                "rotation can give: the vertices it moves are skinned linearly at those frames "
                                f"({fallback} vertex-frames in the first chunk with one)",
                                f"/nodes/{pr.inst.node}/skin")
        return finite


_LINEAR = LinearBlend()
STRATEGIES = {"lbs": LinearBlend, "dqs": DualQuaternion}


def strategy(name: str):
    """The skinning strategy called ``name`` (``"lbs"`` or ``"dqs"``)."""
    return STRATEGIES[name]()


def mirrored(node_world: np.ndarray) -> np.ndarray:
    """[F] bool: frames where a node's world transform has a negative determinant (glTF: its
    triangles turn clockwise, so face normals of the placed triangles flip back)."""
    return np.linalg.det(node_world[:, :3, :3]) < 0
