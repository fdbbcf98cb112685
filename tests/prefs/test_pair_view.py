"""The pair pictures and waypoints a judge sees: the paper's prompt format, PNGs of the asked size, one per side,
the same bytes for the same input, different pictures for different plans."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from gendrive.prefs.pair_view import AGENT_BLUE, EGO_ORANGE, PLAN_GREEN, plan_waypoints, render_pair_images

from .scenes import BRAKES, HITS, LEAVES_ROAD, stopped_car_scene


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int64)


def has_colour(image: np.ndarray, colour: str, tol: int = 12) -> bool:
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    return bool((np.abs(image - rgb).max(axis=-1) <= tol).any())


def test_waypoints_are_the_stored_ego_states_with_velocity_components():
    scene = stopped_car_scene()
    for sample in (BRAKES, HITS, LEAVES_ROAD):
        w = plan_waypoints(scene, sample)
        ego = scene.states[sample, 0]
        assert w.shape == (10, 5) and w.dtype == np.float64
        np.testing.assert_allclose(w[:, :3], ego[:, :3])
        np.testing.assert_allclose(np.hypot(w[:, 3], w[:, 4]), ego[:, 3], atol=1e-9)
        np.testing.assert_allclose(np.arctan2(w[:, 4], w[:, 3])[ego[:, 3] > 0], ego[ego[:, 3] > 0, 2], atol=1e-9)
    hits = plan_waypoints(scene, HITS)
    np.testing.assert_allclose(hits[:, 0], 4.0 * np.arange(1, 11), atol=1e-4)  # 8 m/s, 2 Hz
    np.testing.assert_allclose(hits[:, 3], 8.0, atol=1e-4)
    assert plan_waypoints(scene, LEAVES_ROAD)[-1, 1] < -1.0  # turned right: negative y in the ego frame


@pytest.mark.parametrize("size", [512, 300])
def test_each_side_is_a_png_of_the_asked_size_in_the_prompt_colours(size):
    scene = stopped_car_scene()
    a, b = render_pair_images(scene, BRAKES, LEAVES_ROAD, size_px=size)
    for png in (a, b):
        assert png.startswith(b"\x89PNG")
        image = Image.open(io.BytesIO(png))
        assert image.size == (size, size)
        rgb = pixels(png)
        assert all(has_colour(rgb, c) for c in (EGO_ORANGE, PLAN_GREEN, AGENT_BLUE))
    assert not np.array_equal(pixels(a), pixels(b))


def test_the_same_input_gives_the_same_bytes_and_only_the_plans_differ():
    scene = stopped_car_scene()
    a, b = render_pair_images(scene, BRAKES, HITS)
    assert render_pair_images(scene, BRAKES, HITS) == (a, b)
    same_a, same_b = render_pair_images(scene, HITS, HITS)
    assert same_a != same_b  # the captions differ
    assert pixels(render_pair_images(scene, HITS, BRAKES)[0]).tolist() != pixels(a).tolist()
    # the ego at t sits at the centre: the centre pixel is the ego's orange box
    centre = pixels(a)[256 - 2 : 256 + 3, 256 - 2 : 256 + 3].reshape(-1, 3)
    assert has_colour(centre[None], EGO_ORANGE, tol=30)


def test_a_sample_outside_the_scene_is_refused():
    scene = stopped_car_scene()
    with pytest.raises(ValueError, match="sample 3 outside its 3 samples"):
        plan_waypoints(scene, 3)
    with pytest.raises(ValueError, match="outside"):
        render_pair_images(scene, 0, -1)
