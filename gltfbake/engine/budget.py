"""What a bake may cost: the size check made before any vertex data is decoded, and how many
frames one kernel product and one streamed chunk hold."""
from __future__ import annotations

from dataclasses import dataclass

from ..skin import kernel
from ..gltf import meshopt
from ..skin.primitives import declared
from .frames import normal_rows

WORLD_CACHE_BYTES = 64 << 20  # all frames' world matrices are kept when they fit in this
CHUNK_WORK = 64 << 20  # node and joint matrices of one chunk of frames, at most
GROUP_BYTES = 64 << 20  # what one group of frames (the kernel's products) holds at most


# What each baked primitive (each GPU instance is one) costs besides its vertices, measured: 15.6 KB
# for a 3-vertex instance, and its node, joint and normal matrices per frame (float64 4x4)
PRIMITIVE_BYTES, PRIMITIVE_FRAME_BYTES = 16 << 10, 3 * 128


def check_size(asset, scene, gpu_instances: bool, frames: int, normals: bool, limit: int | None) -> None:
    """Refuse, from the sizes the accessors declare and before any vertex data is decoded, a
    bake of ``scene`` at ``frames`` times whose frames plus decoded geometry would exceed
    ``limit`` bytes (None: no limit); each GPU instance is a primitive of its own, with its
    frames and its fixed cost."""
    if limit is None:
        return
    total = 0
    decoded: dict = {}
    for inst in asset.instances(scene, gpu_instances=False):
        copies = asset.declared_instances(inst.node) if gpu_instances else 1
        for p in range(len(asset.gltf.meshes[inst.mesh].primitives or [])):
            if (inst.mesh, p) not in decoded:
                decoded[inst.mesh, p] = declared(asset.doc, asset.accessors, inst.mesh, p)
            d = decoded[inst.mesh, p]
            if d is not None:
                per_frame = 12 * (d.vertices + (max(d.vertices, d.triangles) if normals else 0))
                total += copies * (frames * (per_frame + PRIMITIVE_FRAME_BYTES) + d.triangles * 12 + PRIMITIVE_BYTES)
    total += sum(d.static_bytes() for d in decoded.values() if d is not None)
    total += meshopt.decoded_bytes(asset.gltf, [k for k, d in decoded.items() if d is not None])
    if total > limit:
        if total >= 1 << 100:
            gib = f"about 10^{len(str(total >> 30)) - 1}"
        else:  # (0.1 GiB and up in tenths; below, three figures: 0.0 GiB said nothing)
            gib = f"{total / 2**30:.1f}" if total >= 2**30 // 10 else f"{total / 2**30:.3g}"
        raise asset.doc.error(f"the bake would hold {gib} GiB ({frames} frames, with the decoded "
                              f"geometry); the limit is {limit / 2**30:.3g} GiB (--max-output-gb)")


@dataclass(frozen=True)
class Budget:
    """Bytes per frame of a bake and the frames per kernel product.

    ``frame_bytes``: the output of one frame; ``frame_cost``: all one frame allocates (its
    output, the local, world and temporary node matrices, joint and normal matrices, and the
    skinning method's own copies), by which chunks are sized; ``matrices``: the matrices alone;
    ``group_frames``: frames per kernel product.  Every chunk starts at a multiple of it, so the
    bytes do not depend on how a writer walks the bake."""

    frame_bytes: int
    frame_cost: int
    matrices: int
    group_frames: int

    @classmethod
    def of(cls, asset, clip, geoms: list, joints: int, needed: list, normals: bool, extra_copies: int) -> Budget:
        """``geoms``: the baked primitives' geometry; ``joints``: their joint matrices per frame
        (one per rigid primitive); ``needed``: the nodes whose world matrices are evaluated."""
        frame_bytes = sum(12 * (g.vertex_count + (normal_rows(g) if normals else 0)) for g in geoms)
        matrices = asset.hierarchy.frame_bytes(clip, needed) + 128 * 3 * joints
        # The group is the most frames (up to the kernel's default) whose frames of a linear
        # blend bake with normals fit GROUP_BYTES, so that neither --no-normals nor the
        # skinning method changes it.
        full = matrices + sum(12 * (g.vertex_count + normal_rows(g)) for g in geoms)
        group = kernel.GROUP_FRAMES
        while group > 1 and group * full > GROUP_BYTES:
            group //= 2
        return cls(frame_bytes, frame_bytes * (1 + extra_copies) + matrices, matrices, group)

    def result_step(self) -> int:
        """Frames per span when the whole bake is made in memory: the kernel's own frame block
        (spans cost nothing), fewer where node matrices are many; a multiple of the group."""
        g = self.group_frames
        return max(g, min(kernel.BLOCK_FRAMES, CHUNK_WORK // max(1, self.frame_cost - self.frame_bytes)) // g * g)
