"""Frame timing: warm-up, interleaving, statistics (no timed assertions)."""

from __future__ import annotations

import pytest

from foveated.errors import FoveatedError
from foveated.render.timing import FrameStats, time_frames


def test_frame_stats_by_hand():
    s = FrameStats((4.0, 1.0, 3.0, 2.0, 10.0))
    assert s.to_dict() == {"median": 3.0, "mean": 4.0, "min": 1.0, "max": 10.0, "frames": 5}


@pytest.mark.gl
def test_warmup_then_interleaved(gl):
    calls = []
    stats = time_frames({"r": lambda: calls.append("r"), "f": lambda: calls.append("f")}, frames=3, warmup=2)
    assert calls == ["r", "f"] * 5
    assert set(stats) == {"r", "f"} and len(stats["r"].times_ms) == 3
    assert all(t >= 0 for t in stats["f"].times_ms)
    from foveated.render.context import is_software

    if is_software():  # CPU time per frame is recorded on llvmpipe, and only there
        assert len(stats["r"].cpu_ms) == 3 and "cpu_median" in stats["r"].to_dict()
    else:
        assert stats["r"].cpu_ms is None


@pytest.mark.parametrize("kw", [{"frames": 0}, {"frames": 2.5}, {"warmup": -1}])
def test_bad_counts(kw):
    with pytest.raises(FoveatedError):
        time_frames({"a": lambda: None}, **kw)


@pytest.mark.gl
def test_timer_query_path_runs_on_any_driver(gl):
    """The GPU path (GL_TIME_ELAPSED around the frame) runs here too, so a GPU machine does not
    meet it for the first time: it returns a finite, non-negative time in ms and no CPU time.
    (On llvmpipe the number itself is wrong, the last tile only: that is why it is not used there.)"""
    import math

    import numpy as np

    from foveated.render.context import get_context
    from foveated.render.timing import _timer

    ctx = get_context()
    fbo = ctx.simple_framebuffer((64, 64))
    drawn = []

    def frame():
        fbo.use()
        fbo.clear(0.25, 0.5, 0.75, 1.0)
        drawn.append(1)

    ms, cpu = _timer(ctx, software=False)(frame)
    assert drawn == [1] and cpu is None
    assert math.isfinite(ms) and ms >= 0.0
    px = np.frombuffer(fbo.read(components=4), np.uint8).reshape(64, 64, 4)
    assert (px[..., :3] == [64, 128, 191]).all()
    fbo.release()
