import math

import numpy as np
import pytest
import torch

from gendrive.features import SMALL, FutureFeature
from gendrive.models.dynamics import Action, Unicycle, state_from_history
from gendrive.testing import random_sample

F = FutureFeature


def reference_rollout(state, actions, interval=0.5, dt=0.1):
    """Step-by-step Python reference of the module docstring's equations, for one agent."""
    x, y, h, v = (float(s) for s in state)
    out = []
    for a, w in actions.tolist():
        for _ in range(round(interval / dt)):
            v_new = max(v + a * dt, 0.0)
            h_new = h + w * dt
            x += dt * 0.5 * (v + v_new) * math.cos(0.5 * (h + h_new))
            y += dt * 0.5 * (v + v_new) * math.sin(0.5 * (h + h_new))
            v, h = v_new, h_new
            out.append([x, y, math.atan2(math.sin(h), math.cos(h)), v])
    return torch.tensor(out)


def test_rollout_matches_the_step_by_step_equations_including_the_speed_clamp():
    f = Unicycle()
    gen = torch.Generator().manual_seed(0)
    state = torch.tensor([[1.0, -2.0, 0.3, 2.0], [0.0, 0.0, -3.0, 0.5]], dtype=torch.float64)
    actions = torch.randn(2, 10, 2, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 0.4], dtype=torch.float64)
    actions[0, 2:5, Action.ACCELERATION] = -4.0  # brakes to a standstill, then accelerates again from 0
    dense = f.rollout(state, actions, dense=True)
    for i in range(2):
        np.testing.assert_allclose(dense[i].numpy(), reference_rollout(state[i], actions[i]).numpy(), atol=1e-5)
    assert (dense[..., F.SPEED] >= 0).all()
    assert (dense[0, 10:25, F.SPEED] == 0).any()  # the clamp did bind
    sparse = f.rollout(state, actions)
    assert sparse.shape == (2, 10, 4)
    torch.testing.assert_close(sparse, dense[:, 4::5])


def test_zero_actions_drive_straight_and_a_constant_yaw_rate_follows_a_circle():
    f = Unicycle()
    state = torch.tensor([0.0, 0.0, 0.5, 10.0])
    straight = f.rollout(state, torch.zeros(10, 2))
    t = torch.arange(1, 11) * 0.5
    torch.testing.assert_close(straight[:, F.X], 10 * t * math.cos(0.5))
    torch.testing.assert_close(straight[:, F.Y], 10 * t * math.sin(0.5))
    omega, v = 0.4, 8.0
    arc = f.rollout(torch.tensor([0.0, 0.0, 0.0, v]), torch.tensor([[0.0, omega]]).repeat(10, 1))
    exact_x, exact_y = v / omega * torch.sin(omega * t), v / omega * (1 - torch.cos(omega * t))
    # midpoint rule on a circle: chord v dt vs arc, relative error (omega dt)^2 / 24 ~ 7e-5
    assert torch.hypot(arc[:, F.X] - exact_x, arc[:, F.Y] - exact_y).max() < 5e-3


def test_rollout_broadcasts_one_start_state_over_samples_and_is_differentiable():
    f = Unicycle()
    state = torch.tensor([[0.0, 0.0, 0.0, 5.0], [3.0, 1.0, 1.0, 2.0]], dtype=torch.float64)  # (N, 4)
    actions = torch.rand(4, 2, 3, 2, dtype=torch.float64)  # (S, N, T, 2); accelerating: away from the clamp's kink
    assert f.rollout(state, actions).shape == (4, 2, 3, 4)
    a = actions[0].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: f.rollout(state, x), (a,))


def test_inverse_of_rollout_recovers_the_actions_while_speed_stays_positive():
    f = Unicycle()
    state = torch.tensor([2.0, 1.0, -0.5, 12.0])
    actions = torch.stack([torch.linspace(-1.5, 1.5, 10), torch.linspace(0.3, -0.3, 10)], -1)
    recovered, ok = f.inverse(state, f.rollout(state, actions))
    assert ok.all()
    torch.testing.assert_close(recovered, actions, atol=1e-4, rtol=0)


def test_inverse_marks_and_zeroes_intervals_with_an_unobserved_end():
    f = Unicycle()
    states = torch.rand(1, 5, 4) + 1
    valid = torch.tensor([[True, True, False, True, True]])
    actions, ok = f.inverse(torch.rand(1, 4) + 1, states, valid)
    assert ok.tolist() == [[True, True, False, False, True]]
    assert (actions[~ok] == 0).all()


def test_state_from_history_reads_pose_and_speed_at_the_current_step():
    sample = random_sample(SMALL, seed=1, num_agents=5)
    state = state_from_history(torch.from_numpy(sample["agents"]))
    last = sample["agents"][:5, -1]
    np.testing.assert_allclose(state[:5, :3].numpy(), last[:, :3])
    np.testing.assert_allclose(state[:5, F.SPEED].numpy(), np.hypot(last[:, 3], last[:, 4]), rtol=1e-6)


def round_trip_errors(current, future, valid):
    """Position errors [m] of f(f^{-1}(x)) against x, for agents observed over the whole horizon."""
    f = Unicycle()
    actions, _ = f.inverse(current, future, valid)
    rebuilt = f.rollout(current, actions)
    full = valid.all(-1)
    err = torch.hypot(rebuilt[..., F.X] - future[..., F.X], rebuilt[..., F.Y] - future[..., F.Y])[full]  # (A, T)
    heading_err = torch.remainder(rebuilt[..., F.HEADING] - future[..., F.HEADING] + math.pi, 2 * math.pi) - math.pi
    return err, heading_err[full].abs(), (rebuilt[..., F.SPEED] - future[..., F.SPEED])[full].abs()


def test_round_trip_reproduces_synthetic_trajectories():
    # random_sample integrates constant acceleration / yaw rate at 0.01 s with forward Euler, not our scheme
    samples = [random_sample(SMALL, seed=s) for s in range(20)]
    current = state_from_history(torch.from_numpy(np.stack([s["agents"][: SMALL.num_predicted] for s in samples])))
    future = torch.from_numpy(np.stack([s["future"] for s in samples]))
    valid = torch.from_numpy(np.stack([s["future_valid"] for s in samples]))
    err, heading_err, speed_err = round_trip_errors(current, future, valid)
    assert len(err) > 100
    assert heading_err.max() < 1e-4 and speed_err.max() < 1e-4
    assert err.max() < 0.1  # [m] over 5 s: Euler at 0.01 s vs midpoint at 0.1 s


def logged_states(scenario, steps):
    """(A, len(steps), 4) x, y (relative to each agent's position at t), heading, speed of every agent."""
    tr = scenario.agents
    xy = np.stack([tr.x[:, steps], tr.y[:, steps]], -1) - np.stack([tr.x, tr.y], -1)[:, scenario.current_index, None]
    speed = np.hypot(tr.vx[:, steps], tr.vy[:, steps])
    return np.concatenate([xy, tr.heading[:, steps, None], speed[..., None]], -1), tr.valid[:, steps]


def test_round_trip_reproduces_real_logged_trajectories(data_root):
    """f(f^{-1}(x)) on the logged 0.5 s futures of real WOMD vehicles moving faster than 1 m/s at t.

    Stated tolerance: headings and speeds exact (1e-3); positions at 5 s within 0.5 m for the median vehicle and
    within 2 m for 90% of them (the logged speed and box heading do not exactly integrate to the logged motion;
    on all 72 files: 307 vehicles, median 0.32 m, 90th percentile 1.40 m, max 4.8 m).
    """
    from gendrive.data import AgentType, read_scenarios

    root = data_root / "womd_gpudrive_json"
    if not root.exists():
        pytest.skip(f"real data not available at {root}")
    scenarios = [s for path in sorted(root.iterdir())[:30] for s in read_scenarios(path)]  # a read error fails
    assert len(scenarios) == 30
    currents, futures, valids = [], [], []
    for s in scenarios:
        steps = s.current_index + round(0.5 / s.dt) * np.arange(11)
        if steps[-1] >= s.num_steps:
            continue
        states, valid = logged_states(s, steps)
        keep = (s.agents.types == AgentType.VEHICLE) & valid[:, 0] & (states[:, 0, F.SPEED] > 1.0)
        currents.append(states[keep, 0])
        futures.append(states[keep, 1:])
        valids.append(valid[keep, 1:])
    current = torch.tensor(np.concatenate(currents), dtype=torch.float32)
    future = torch.tensor(np.concatenate(futures), dtype=torch.float32)
    err, heading_err, speed_err = round_trip_errors(current, future, torch.from_numpy(np.concatenate(valids)))
    final = err[:, -1]
    assert len(final) > 50
    assert heading_err.max() < 1e-3 and speed_err.max() < 1e-3
    assert final.median() < 0.5
    assert torch.quantile(final, 0.9) < 2.0
