"""The allocator controls fuse uses, from :mod:`mocap.base` (where they live, shared with the app layer's pipeline)."""
from mocap.base import large_arrays_mapped, release_freed_memory

__all__ = ["large_arrays_mapped", "release_freed_memory"]
