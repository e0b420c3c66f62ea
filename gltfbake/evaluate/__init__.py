"""Evaluation over time: clips and samplers, which times, batched transforms, the node hierarchy."""
