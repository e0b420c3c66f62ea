"""Geometry and skinning: primitives, skin inputs, the linear blend kernel (and its C epilogue), dual quaternions."""
