"""Optuna searches for ``pse design --search cmaes|tpe`` (:func:`optuna_search`), beside
SciPy's differential evolution of :func:`pse_taichi.analysis.design.run_design`.

An ask/tell loop over an in-memory Optuna study: each generation asks ``N = max(popsize x
number of variables, 5)`` candidates (the size of a differential-evolution population),
judges them as one batch through the ``batch(None, xs)`` closure of ``run_design`` (so the
candidates' table, ``--resume``, the progress lines and the scores are those of every
search) and tells the scores.  Generation 0 and then ``maxiter`` generations, as
differential evolution counts them: the same arguments judge as many candidates.

Generation 0 is ``N`` uniform draws (``x0``, an enqueued ``--start``, the first of them); then

* ``cmaes``: CMA-ES (:class:`optuna.samplers.CmaEsSampler`, the ``cmaes`` package) of
  population ``N``, each parameter scaled to 0..1, from the middle of the box with a step
  of 1/6 (it learns from the candidates it asked for only, not from generation 0's);
* ``tpe``: the tree-structured Parzen estimator (:class:`optuna.samplers.TPESampler`,
  multivariate, a constant liar so that the candidates of one batch differ) of every
  candidate so far.

Both are seeded by the problem's seed and told every score in the order asked, so a run
is the same candidates again, and a resumed run (whose scores come from the table)
replays the candidates of the table and goes on.

Optuna is imported here, inside the functions, so that ``import pse_taichi`` and
``pse --help`` do not load it.
"""
from __future__ import annotations

import logging
import warnings

OPTUNA_SEARCHES = {"cmaes": "CMA-ES", "tpe": "TPE"}


def optuna_search(prob, search: str, batch, popsize: int, maxiter: int, x0=None) -> str:
    """Run search ``search`` (a key of :data:`OPTUNA_SEARCHES`) over ``prob``'s variables
    (a :class:`pse_taichi.analysis.design.Problem`); ``batch(None, xs)`` judges a list of
    candidates (parameter tuples, SI units) and returns their scores (lower is better).
    ``x0``: a first candidate (clipped to the bounds).  Returns the search's message."""
    import optuna      # ImportError where an install lacks it: the caller says what to install
    from optuna.distributions import FloatDistribution

    names = [v.label for v in prob.variables]
    dists = {v.label: FloatDistribution(v.lo, v.hi) for v in prob.variables}
    n = max(popsize * len(names), 5)
    seed = prob.seed
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(logging.WARNING)       # no line per trial
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            # (the first generation is the samplers' uniform draws either way: Optuna infers
            # the space CMA-ES and multivariate TPE sample from the trials already told)
            if search == "tpe":
                sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=n, multivariate=True,
                                                     constant_liar=True)
            else:
                sampler = optuna.samplers.CmaEsSampler(seed=seed, popsize=n, n_startup_trials=n,
                                                       warn_independent_sampling=False)
            study = optuna.create_study(direction="minimize", sampler=sampler)
            if x0 is not None:
                study.enqueue_trial({v.label: min(max(float(x), v.lo), v.hi) for v, x in zip(prob.variables, x0)})
            for _gen in range(maxiter + 1):
                trials = [study.ask(dists) for _ in range(n)]
                scores = batch(None, [tuple(t.params[k] for k in names) for t in trials])
                for t, s in zip(trials, scores):
                    study.tell(t, float(s))
    finally:
        optuna.logging.set_verbosity(verbosity)
    return (f"{OPTUNA_SEARCHES[search]} (Optuna {optuna.__version__}): {maxiter + 1} generations of {n} "
            f"candidates")
