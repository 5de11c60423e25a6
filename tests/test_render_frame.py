"""The in-memory frame renderer (``render.loop.render_frame``) and the emitter's public way to
be handed a light set (``set_frame_lights``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mi_tspenv.render.loop import RenderConfig, open_session, render_frame

ROOT = Path(__file__).resolve().parents[1]


def test_a_light_set_handed_over_renders_as_the_emitters_own(tmp_path):
    cfg = RenderConfig(scene=str(ROOT / "scenes" / "spheres.xml"), out=str(tmp_path / "o"),
                       sequence="flame", n_frames=4, env_resolution=(32, 16),
                       resolution=(16, 12), spp=2, cache_dir=str(tmp_path / "store"))
    session = open_session(cfg)
    own, info = render_frame(session, 2)
    assert info["frame"] == 2 and session.env.frame_index == 2
    lights2, lights0 = session.env.lights[2], session.env.lights[0]
    handed, info = render_frame(session, 2, lights2)
    assert np.array_equal(own, handed) and info["lights"] == len(lights2.lights)
    session.env.set_frame_lights(2, lights0)  # frame 2's background, frame 0's lights
    assert session.env.frame_lights is lights0 and session.env.frame_index == 2
    other, _ = render_frame(session, 2, lights0)
    assert not np.array_equal(own, other)
