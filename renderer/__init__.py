"""Light transport for slabfit: phase functions, the laser-slab forward model, Mitsuba scenes.

This package knows physics and nothing of files or fits. The compute backend
(Dr.Jit LLVM/CUDA, or numpy) is chosen in one place, :mod:`renderer.backend`.
"""
