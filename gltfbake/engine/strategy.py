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


class DualQuaternion:
    """UsdSkel's dual-quaternion skinning for skinned primitives; rigid ones move linearly (one
    joint: the two agree), as do the vertices of a joint whose matrix reflects."""

    name = "dqs"
    extra_frame_cost = 1  # a reflection's linear fallback is skinned beside the output

    def skin_all(self, bake, jobs: list) -> list:
        """Every :class:`Job` of one span of frames (see :meth:`LinearBlend.skin_all`): rigid
        primitives linearly, in one batch; skinned ones with one decomposition of the joint
        matrices per joint key, every primitive's tasks on the pool together."""
        rigid = [i for i, job in enumerate(jobs) if not job.plan.skinned]
        skinned = [i for i, job in enumerate(jobs) if job.plan.skinned]
        finite = [True] * len(jobs)
        if rigid:
            for i, ok in zip(rigid, _LINEAR.skin_all(bake, [jobs[i] for i in rigid])):
                finite[i] = ok
        decomposed: dict = {}
        for i in skinned:
            if jobs[i].joints not in decomposed:
                decomposed[jobs[i].joints] = dqs.Decomposed.of(jobs[i].mats)
        done = dqs.skin_batch([(jobs[i].plan.kernel, decomposed[jobs[i].joints], jobs[i].coef, jobs[i].pos, jobs[i].nrm)
                               for i in skinned], bake.threads, bake.group_frames) if skinned else []
        for i, (ok, fallback) in zip(skinned, done):
            finite[i] = ok
            self._warn_reflection(bake, jobs[i].pr, jobs[i].plan, fallback)
        return finite

    @staticmethod
    def _warn_reflection(bake, pr, plan, fallback: int) -> None:
        if fallback and not plan.reflection_warned:
            plan.reflection_warned = True
            bake.asset.doc.warn(f"{pr.key}: a joint matrix has a reflection (negative determinant), which no "
                                "rotation can give: the vertices it moves are skinned linearly at those frames "
                                f"({fallback} vertex-frames in the first chunk with one)",
                                f"/nodes/{pr.inst.node}/skin")


_LINEAR = LinearBlend()
STRATEGIES = {"lbs": LinearBlend, "dqs": DualQuaternion}


def strategy(name: str):
    """The skinning strategy called ``name`` (``"lbs"`` or ``"dqs"``)."""
    return STRATEGIES[name]()


def mirrored(node_world: np.ndarray) -> np.ndarray:
    """[F] bool: frames where a node's world transform has a negative determinant (glTF: its
    triangles turn clockwise, so face normals of the placed triangles flip back)."""
    return np.linalg.det(node_world[:, :3, :3]) < 0
