"""Pluggable planners: name -> ``plan(problem, params) -> PlanResult``."""

from __future__ import annotations

import importlib
from collections.abc import Callable

from planner.params import PlanParams
from planner.types import PlanResult, Problem

PlannerFn = Callable[[Problem, PlanParams], PlanResult]

# name -> "module:function"; imported on first use so one planner's cost is not paid by all.
PLANNERS: dict[str, str] = {
    "behavioral": "planner.behavioral:plan",
    "behavioral-thesis": "planner.behavioral.thesis:plan",  # thesis Algorithms 7-11, as printed
    "graph": "planner.graph:plan",
    "lawnmower": "planner.lawnmower:plan",
    "optimized": "planner.optimized:plan",
}

DEFAULT_PLANNER = "behavioral"


def get_planner(name: str) -> PlannerFn:
    try:
        target = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}") from None
    module_name, func_name = target.split(":")
    return getattr(importlib.import_module(module_name), func_name)
