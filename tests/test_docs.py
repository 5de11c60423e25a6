"""Documentation that code can check: parameter lists, references inside the repository."""

from __future__ import annotations

from dataclasses import fields

from mi_tspenv.tsp.resolution import ResolutionParams
from mi_tspenv.tsp.sampler import TSPSampler
from mi_tspenv.tsp.strata import StrataParams
from mi_tspenv.tsp.superpixels import SuperpixelParams
from mi_tspenv.tsp.target import TargetParams


def test_tsp_sampler_docstring_names_every_parameter():
    doc = TSPSampler.__doc__
    missing = [f.name for cls in (SuperpixelParams, StrataParams, ResolutionParams, TargetParams)
               for f in fields(cls) if f"``{f.name}``" not in doc]
    assert missing == []
