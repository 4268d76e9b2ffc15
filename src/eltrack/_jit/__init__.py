"""Compiler plumbing for the compiled kernels.

Specialisation and cache keys, borrowed views, stack arrays, the bridge to models written in
Python, intrinsics and small linear algebra.
"""
