"""The torch training base that seg2d and det3d share: process-group set-up (:mod:`trainbase.distributed`),
one checkpoint schema and its loader (:mod:`trainbase.checkpoint`) and the resume helpers
(:mod:`trainbase.resume`).

It sits above ``scenes`` (which stays numpy-only) and below ``seg2d`` and ``det3d``; it imports nothing of
theirs, so each package keeps its own model and config code and states only what is its own.
"""
