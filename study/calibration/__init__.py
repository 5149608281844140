"""Calibration: fitting the simulated participants' population to a study's published results.

``spec`` reads the calibration file (targets, free parameters with their priors, budget, seeds);
``statistics`` computes each target's statistic from a simulated pilot's tables (the same statistics the
analysis reports); ``simulators`` runs one simulated pilot for a parameter vector and a seed (``PilotSimulator``:
the real session code, a population derived as a sweep cell derives it; ``ToySimulator``: a cheap stand-in with
the same interface, for tests and for trying the command); ``inference`` is neural posterior estimation with
``sbi``; ``state`` the on-disk record that makes a run resumable; ``runner`` drives a run on the sweep engine's
backends; ``responses`` fits the response model's weights offline (statsmodels' ``OrderedModel``) against the
Likert targets; ``report`` writes ``calibration.md`` and its figure. docs/calibration.md describes them for a
user.
"""
