import json

import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from sklearn.gaussian_process import GaussianProcessRegressor

from pedopt.doe import (
    DOEState,
    KrigingModel,
    _kernel,
    _neg_log_marginal_likelihood,
    maximin_lhs,
    propose_infill,
    run_doe,
    scale_to_bounds,
    scale_to_unit,
)

LO3, HI3 = np.array([-1.0, 0.0, 10.0]), np.array([1.0, 2.0, 20.0])


def smooth2(X):
    """Two smooth objectives on the LO3/HI3 box."""
    U = scale_to_unit(X, LO3, HI3)
    return np.column_stack(
        [np.sin(3 * U[:, 0]) + U[:, 1] ** 2 + 0.5 * U[:, 2], np.exp(U[:, 0] - U[:, 2]) * U[:, 1]]
    )


def rough2(X):
    """Two objectives a Kriging model cannot fit well with a few dozen points."""
    U = scale_to_unit(X, LO3, HI3)
    return np.column_stack([np.sin(40 * U.sum(1)), np.cos(35 * U[:, 0] * U[:, 1]) + U[:, 2]])


def doe_kwargs(**overrides):
    kwargs = dict(n_initial=10, batch_size=6, budget=34, q2_target=0.999, min_distance=0.05, seed=3)
    kwargs.update(overrides)
    return kwargs


# --------------------------------------------------------------------------- LHS


def test_lhs_has_one_point_per_bin_in_every_dimension():
    n = 23
    U = maximin_lhs(n, 6, np.random.default_rng(0))
    assert U.shape == (n, 6)
    assert np.all((U >= 0) & (U < 1))
    for k in range(6):
        np.testing.assert_array_equal(np.sort(np.floor(U[:, k] * n)), np.arange(n))


def test_maximin_beats_median_random_lhs():
    n, d = 20, 4
    # A single candidate and no swaps is a plain random Latin hypercube.
    plain = [
        pdist(maximin_lhs(n, d, np.random.default_rng(s), n_candidates=1, n_swaps=0)).min()
        for s in range(40)
    ]
    best = pdist(maximin_lhs(n, d, np.random.default_rng(99))).min()
    assert best > np.median(plain)
    assert best > np.max(plain)


def test_lhs_reproducible_for_a_seed():
    a = maximin_lhs(15, 3, np.random.default_rng(5))
    b = maximin_lhs(15, 3, np.random.default_rng(5))
    c = maximin_lhs(15, 3, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_scaling_round_trip_and_validation():
    U = np.random.default_rng(0).random((7, 3))
    X = scale_to_bounds(U, LO3, HI3)
    assert np.all((X >= LO3) & (X <= HI3))
    np.testing.assert_allclose(scale_to_unit(X, LO3, HI3), U)
    with pytest.raises(ValueError, match=r"lower\[1\] = 2.0, upper\[1\] = 2.0"):
        scale_to_bounds(U, [0, 2, 0], [1, 2, 1])
    with pytest.raises(ValueError, match="equal length"):
        scale_to_bounds(U, [0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match=r"U must be a 2-D array of shape \(n, 3\)"):
        scale_to_bounds(U[:, :2], LO3, HI3)
    with pytest.raises(ValueError, match="n must be an integer >= 2"):
        maximin_lhs(1, 3, np.random.default_rng(0))


# --------------------------------------------------------------------------- Kriging


def test_fast_likelihood_matches_sklearn():
    rng = np.random.default_rng(2)
    U, y = rng.random((25, 4)), rng.normal(size=25)
    kernel = _kernel(4)
    theta = kernel.theta + rng.normal(scale=0.5, size=kernel.theta.size)
    gp = GaussianProcessRegressor(kernel, alpha=0.0, optimizer=None).fit(U, y)
    lml, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
    value, our_grad = _neg_log_marginal_likelihood(theta, U, y)
    assert value == pytest.approx(-lml, rel=1e-10)
    np.testing.assert_allclose(our_grad, -grad, rtol=1e-8, atol=1e-10)


def test_closed_form_loo_equals_refit_without_each_point():
    X = scale_to_bounds(maximin_lhs(30, 3, np.random.default_rng(1)), LO3, HI3)
    F = smooth2(X) + np.random.default_rng(2).normal(scale=0.05, size=(30, 2))
    model = KrigingModel(LO3, HI3, seed=0).fit(X, F)
    U = scale_to_unit(X, LO3, HI3)
    brute = np.empty_like(F)
    for j, gp in enumerate(model.gps_):
        y = (F[:, j] - model.y_mean_[j]) / model.y_scale_[j]
        for i in range(len(X)):
            keep = np.arange(len(X)) != i
            refit = GaussianProcessRegressor(gp.kernel_, alpha=0.0, optimizer=None)
            refit.fit(U[keep], y[keep])
            brute[i, j] = (y[i] - refit.predict(U[i : i + 1])[0]) * model.y_scale_[j]
    loo = model.loo_residuals()
    assert loo.shape == (30, 2)
    np.testing.assert_allclose(loo, brute, rtol=1e-6, atol=1e-9 * np.abs(brute).max())


def test_q2_high_on_smooth_function_and_low_on_noise():
    X = scale_to_bounds(maximin_lhs(40, 3, np.random.default_rng(0)), LO3, HI3)
    smooth = KrigingModel(LO3, HI3).fit(X, smooth2(X)).q2()
    noise = KrigingModel(LO3, HI3).fit(X, np.random.default_rng(1).normal(size=(40, 2))).q2()
    assert smooth.shape == (2,)
    assert np.all(smooth > 0.99)
    assert np.all(noise < 0.3)
    # Q^2 is computed in objective units; standardisation must cancel.
    F = smooth2(X)
    loo = KrigingModel(LO3, HI3).fit(X, F).loo_residuals()
    np.testing.assert_allclose(smooth, 1 - (loo**2).sum(0) / ((F - F.mean(0)) ** 2).sum(0))


def test_kriging_predict_interpolates_and_validates():
    X = scale_to_bounds(maximin_lhs(20, 3, np.random.default_rng(0)), LO3, HI3)
    model = KrigingModel(LO3, HI3).fit(X, smooth2(X))
    mean, std = model.predict(X, return_std=True)
    np.testing.assert_allclose(mean, smooth2(X), atol=1e-2)
    assert mean.shape == std.shape == (20, 2)
    with pytest.raises(ValueError, match="not fitted"):
        KrigingModel(LO3, HI3).predict(X)
    with pytest.raises(ValueError, match=r"F must be a 2-D array"):
        KrigingModel(LO3, HI3).fit(X, smooth2(X)[:, 0])
    with pytest.raises(ValueError, match=r"X must be a 2-D array of shape \(n, 3\)"):
        KrigingModel(LO3, HI3).fit(X[:, :2], smooth2(X))


# --------------------------------------------------------------------------- infill


def test_infill_keeps_min_distance_and_bounds():
    X = scale_to_bounds(maximin_lhs(25, 3, np.random.default_rng(0)), LO3, HI3)
    model = KrigingModel(LO3, HI3).fit(X, rough2(X))
    new = propose_infill(model, X, LO3, HI3, 15, 0.2, np.random.default_rng(1))
    assert new.shape == (15, 3)
    assert np.all((new >= LO3) & (new <= HI3))
    U_new, U_old = scale_to_unit(new, LO3, HI3), scale_to_unit(X, LO3, HI3)
    assert cdist(U_new, U_old).min() >= 0.2
    assert pdist(U_new).min() >= 0.2


def test_infill_returns_fewer_rather_than_violating_min_distance():
    X = scale_to_bounds(maximin_lhs(25, 3, np.random.default_rng(0)), LO3, HI3)
    model = KrigingModel(LO3, HI3).fit(X, rough2(X))
    new = propose_infill(model, X, LO3, HI3, 20, 0.35, np.random.default_rng(1))
    assert 0 < len(new) < 20
    U_new, U_old = scale_to_unit(new, LO3, HI3), scale_to_unit(X, LO3, HI3)
    assert cdist(U_new, U_old).min() >= 0.35
    assert len(new) == 1 or pdist(U_new).min() >= 0.35
    none = propose_infill(model, X, LO3, HI3, 5, 2.0, np.random.default_rng(1))
    assert none.shape == (0, 3)


@pytest.mark.parametrize("wiggly_right", [True, False])
def test_infill_concentrates_where_loo_errors_are_large(wiggly_right):
    # Flat on one half of the square, wiggly on the other: a uniform grid leaves large LOO
    # errors only on the wiggly half, and mirroring the function must move the infill with it.
    g = (np.arange(9) + 0.5) / 9
    X = np.array([[a, b] for a in g for b in g])
    wiggly = X[:, 0] > 0.5 if wiggly_right else X[:, 0] < 0.5

    def f(X):
        t = X[:, 0] - 0.5 if wiggly_right else 0.5 - X[:, 0]
        wiggle = np.where(t > 0, np.sin(12 * t) * np.cos(10 * X[:, 1]), 0.0)
        return np.column_stack([wiggle, X[:, 0] + X[:, 1]])

    lo, hi = np.zeros(2), np.ones(2)
    model = KrigingModel(lo, hi).fit(X, f(X))
    loo = np.abs(model.loo_residuals()[:, 0])
    assert loo[wiggly].mean() > 2 * loo[~wiggly].mean()
    new = propose_infill(model, X, lo, hi, 12, 0.03, np.random.default_rng(0))
    assert len(new) == 12
    on_wiggly_half = new[:, 0] > 0.5 if wiggly_right else new[:, 0] < 0.5
    assert on_wiggly_half.mean() >= 0.9


def test_infill_validation():
    X = scale_to_bounds(maximin_lhs(10, 3, np.random.default_rng(0)), LO3, HI3)
    model = KrigingModel(LO3, HI3).fit(X, smooth2(X))
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1, got 0"):
        propose_infill(model, X, LO3, HI3, 0, 0.1, rng)
    with pytest.raises(ValueError, match="min_distance must be a finite real"):
        propose_infill(model, X, LO3, HI3, 3, -0.1, rng)
    with pytest.raises(ValueError, match="bounds have 2 variables but the model has 3"):
        propose_infill(model, X[:, :2], LO3[:2], HI3[:2], 3, 0.1, rng)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        propose_infill(model, X, LO3, HI3, 3, 0.1, 0)


# --------------------------------------------------------------------------- driver


def test_budget_is_never_exceeded_and_last_batch_trimmed():
    sizes = []

    def evaluate(X):
        sizes.append(len(X))
        return rough2(X)

    state = run_doe(evaluate, LO3, HI3, **doe_kwargs(q2_target=1.0))
    assert sizes == [10, 6, 6, 6, 6]
    assert state.X.shape == (34, 3) and state.F.shape == (34, 2)
    assert state.stop_reason == "budget"
    assert [h["n_evaluated"] for h in state.q2_history] == [10, 16, 22, 28, 34]
    assert [h["batch"] for h in state.q2_history] == [0, 1, 2, 3, 4]
    assert all(len(h["q2"]) == 2 for h in state.q2_history)

    sizes.clear()
    state = run_doe(evaluate, LO3, HI3, **doe_kwargs(q2_target=1.0, budget=31))
    assert sizes == [10, 6, 6, 6, 3]
    assert len(state.X) == 31


def test_stops_early_at_q2_target_on_an_easy_function():
    state = run_doe(smooth2, LO3, HI3, **doe_kwargs(budget=200, q2_target=0.99))
    assert state.stop_reason == "q2_target"
    assert len(state.X) < 200
    assert min(state.q2_history[-1]["q2"]) >= 0.99
    assert all(min(h["q2"]) < 0.99 for h in state.q2_history[:-1])


def test_stops_when_no_candidate_is_far_enough():
    state = run_doe(rough2, LO3, HI3, **doe_kwargs(q2_target=1.0, min_distance=2.0))
    assert state.stop_reason == "no_admissible_infill"
    assert len(state.X) == 10


def test_deterministic_for_a_seed():
    a = run_doe(rough2, LO3, HI3, **doe_kwargs())
    b = run_doe(rough2, LO3, HI3, **doe_kwargs())
    c = run_doe(rough2, LO3, HI3, **doe_kwargs(seed=4))
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.F, b.F)
    assert a.q2_history == b.q2_history
    assert not np.array_equal(a.X, c.X)


def test_resume_after_a_kill_matches_uninterrupted_run():
    full = run_doe(rough2, LO3, HI3, **doe_kwargs())
    assert len(full.q2_history) == 5

    checkpoints = []
    calls = []

    def dies_on_fourth_batch(X):
        calls.append(len(X))
        if len(calls) == 4:
            raise KeyboardInterrupt("simulated kill")
        return rough2(X)

    with pytest.raises(KeyboardInterrupt):
        run_doe(
            dies_on_fourth_batch,
            LO3,
            HI3,
            **doe_kwargs(),
            on_batch=lambda s: checkpoints.append(json.dumps(s.to_dict())),
        )
    assert len(checkpoints) == 3
    saved = DOEState.from_dict(json.loads(checkpoints[-1]))
    assert len(saved.X) == 22

    resumed = run_doe(rough2, LO3, HI3, **doe_kwargs(), state=saved)
    np.testing.assert_array_equal(resumed.X, full.X)
    np.testing.assert_array_equal(resumed.F, full.F)
    assert resumed.q2_history == full.q2_history
    assert resumed.stop_reason == full.stop_reason
    assert len(saved.X) == 22  # the caller's state is not modified


def test_on_batch_states_are_snapshots():
    seen = []
    final = run_doe(rough2, LO3, HI3, **doe_kwargs(), on_batch=seen.append)
    assert [len(s.X) for s in seen] == [10, 16, 22, 28, 34]
    assert [len(s.q2_history) for s in seen] == [1, 2, 3, 4, 5]
    assert [s.stop_reason for s in seen] == [None] * 4 + ["budget"]
    assert seen[-1] is final


def test_state_dict_round_trip_is_json_safe():
    state = run_doe(rough2, LO3, HI3, **doe_kwargs(budget=16))
    back = DOEState.from_dict(json.loads(json.dumps(state.to_dict())))
    np.testing.assert_array_equal(back.X, state.X)
    np.testing.assert_array_equal(back.F, state.F)
    assert back.q2_history == state.q2_history and back.stop_reason == state.stop_reason
    with pytest.raises(ValueError, match=r"lacks keys \['F'\]"):
        DOEState.from_dict({"X": [[0.0]], "q2_history": [], "stop_reason": None})


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (dict(n_initial=1), "n_initial must be an integer >= 2, got 1"),
        (dict(n_initial=40), "n_initial must be <= budget=34, got 40"),
        (dict(n_initial=5.0), "n_initial must be an integer >= 2, got 5.0"),
        (dict(batch_size=0), "batch_size must be an integer >= 1, got 0"),
        (dict(q2_target=0.0), r"q2_target must be a finite real in \(0.0, 1.0\], got 0.0"),
        (dict(q2_target=1.2), r"q2_target must be a finite real in \(0.0, 1.0\], got 1.2"),
        (dict(min_distance=-0.1), r"min_distance must be a finite real in \[0.0, inf\]"),
        (dict(seed=-1), "seed must be an integer >= 0, got -1"),
    ],
)
def test_run_doe_rejects_bad_settings(overrides, message):
    with pytest.raises(ValueError, match=message):
        run_doe(smooth2, LO3, HI3, **doe_kwargs(**overrides))


def test_run_doe_rejects_bad_bounds_and_evaluate_output():
    with pytest.raises(ValueError, match=r"lower\[2\] = 10.0, upper\[2\] = 10.0"):
        run_doe(smooth2, LO3, [1.0, 2.0, 10.0], **doe_kwargs(budget=34))
    with pytest.raises(
        ValueError, match=r"shape \(m, n_obj\) = \(10, n_obj >= 1\).*got shape \(10,\)"
    ):
        run_doe(lambda X: X[:, 0], LO3, HI3, **doe_kwargs())
    with pytest.raises(ValueError, match=r"got shape \(9, 2\)"):
        run_doe(lambda X: smooth2(X)[:-1], LO3, HI3, **doe_kwargs())

    def fails_once(X):
        F = smooth2(X)
        F[3, 1] = np.nan
        return F

    with pytest.raises(ValueError, match=r"non-finite objectives for designs \[3\]"):
        run_doe(fails_once, LO3, HI3, **doe_kwargs())

    def changes_n_obj(X):
        return smooth2(X) if len(X) == 10 else smooth2(X)[:, :1]

    with pytest.raises(ValueError, match=r"\(6, 2\) for 6 designs, got shape \(6, 1\)"):
        run_doe(changes_n_obj, LO3, HI3, **doe_kwargs(q2_target=1.0))


def test_resume_rejects_inconsistent_state():
    state = run_doe(rough2, LO3, HI3, **doe_kwargs(budget=16))
    broken = DOEState(state.X, state.F, state.q2_history[:-1])
    with pytest.raises(ValueError, match="must end with the entry for n_evaluated=16"):
        run_doe(rough2, LO3, HI3, **doe_kwargs(), state=broken)
    with pytest.raises(ValueError, match=r"state.X must be a 2-D array of shape \(n, 2\)"):
        run_doe(rough2, LO3[:2], HI3[:2], **doe_kwargs(), state=state)
