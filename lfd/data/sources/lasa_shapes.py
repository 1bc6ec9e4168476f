"""The LASA handwriting dataset's shape names (:mod:`lfd.data.sources.lasa` reads the shapes): apart from the
reader, so that the declared parameters (:mod:`lfd.pipeline.parameters`), which every ``lfd sweep`` checks before
anything runs, take their choices without loading scipy.io."""

from __future__ import annotations

__all__ = ["SHAPES", "MULTI_MODEL_SHAPES", "SINGLE_PATTERN_SHAPES"]

#: The 30 shapes, in the dataset's file names.
SHAPES = (
    "Angle",
    "BendedLine",
    "CShape",
    "DoubleBendedLine",
    "GShape",
    "heee",
    "JShape",
    "JShape_2",
    "Khamesh",
    "Leaf_1",
    "Leaf_2",
    "Line",
    "LShape",
    "Multi_Models_1",
    "Multi_Models_2",
    "Multi_Models_3",
    "Multi_Models_4",
    "NShape",
    "PShape",
    "RShape",
    "Saeghe",
    "Sharpc",
    "Sine",
    "Snake",
    "Spoon",
    "Sshape",
    "Trapezoid",
    "Worm",
    "WShape",
    "Zshape",
)
#: The four shapes whose demonstrations follow more than one pattern.
MULTI_MODEL_SHAPES = ("Multi_Models_1", "Multi_Models_2", "Multi_Models_3", "Multi_Models_4")
#: The 26 shapes with one pattern each.
SINGLE_PATTERN_SHAPES = tuple(s for s in SHAPES if s not in MULTI_MODEL_SHAPES)
