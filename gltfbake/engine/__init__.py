"""The bake engine: a :class:`~gltfbake.engine.bake.Bake` resolves the clip and times, sizes its
budget, prepares one plan per primitive and skins frames with one strategy (LBS or DQS); writers
read it, or its in-memory :class:`~gltfbake.engine.result.BakeResult`, as a
:class:`~gltfbake.engine.frames.FrameSource`."""
