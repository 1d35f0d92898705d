"""Behavioral coverage planner (thesis chapter "Methodology" §2, Algorithms 1-5).

Modules, one job each: :mod:`config` (parameters in loop-ready form), :mod:`cone` (vision cone
and next-point score), :mod:`intermediate` (points taken along a segment), :mod:`rollout`
(straight lines over the sampled orientations), :mod:`turns` (turn annulus and turn headings),
:mod:`behaviors` (one step of behavior 1 or 2), :mod:`autoshift` (Algorithm 5),
:mod:`algorithm` (Algorithm 1's loop), :mod:`boundary` (headings that keep the Dubins joins
inside the field), :mod:`planner` (``plan``: targets to path) and :mod:`thesis` (the thesis's
obstacle variant, Algorithms 7-11, around ``plan``; it uses :mod:`planner.obstacles`, which
imports nothing from here).
"""

from planner.behavioral.planner import plan

__all__ = ["plan"]
