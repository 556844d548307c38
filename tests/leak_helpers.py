"""Helpers of the leak tests: what a car-side object can reach."""

from __future__ import annotations

import gc


def reachable_sim_objects(root: object) -> tuple[list[str], int]:
    """(the class names of twopoint.sim objects reachable from ``root``, how many objects the walk
    visited). The walk follows our own objects and builtin containers (gc referents), not modules
    or classes."""
    seen: set[int] = set()
    todo: list[object] = [root]
    sim_objects: list[str] = []
    while todo:
        o = todo.pop()
        if id(o) in seen or isinstance(o, (type, type(gc))):
            continue
        seen.add(id(o))
        mod = type(o).__module__ or ""
        if mod.startswith("twopoint.sim"):
            sim_objects.append(type(o).__qualname__)
        if mod.startswith(("twopoint", "builtins", "collections")) or isinstance(
            o, (dict, list, tuple, set)
        ):
            todo.extend(gc.get_referents(o))
    return sim_objects, len(seen)
