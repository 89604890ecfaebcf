"""Root seeds of every randomised procedure, in one place, so they stay disjoint.

Monte Carlo trial i of a run with root seed s is ``SeedSequence(s).spawn(n)[i]``
(:func:`usvopt.scenarios.trial_seed`). Different roots give independent streams, so tuning,
training and evaluation never share a draw. Evaluation (Table 5, Table 4) uses
:data:`EVAL_SEED`; nothing is ever tuned or trained on it.
"""

#: Table 5 / Table 4 evaluation trials.
EVAL_SEED = 0
#: Gain tuning of every controller (same procedure and budget for all).
TUNE_SEED = 1001
#: RL training episodes.
RL_TRAIN_SEED = 2002
#: RL policy's recorded evaluation episodes (shipped with the policy, not Table 5's).
RL_CHECK_SEED = 2003
#: GP training data collection.
GP_TRAIN_SEED = 3003
#: GP held-out validation data.
GP_VALID_SEED = 3004
#: Held-out check of the APF layer's collision avoidance (its parameters were chosen on
#: TUNE_SEED trials): ``python -m benchmarks.figures.apf --check N`` and the no-collision test.
APF_CHECK_SEED = 5005
#: Random initial errors of the predefined-time study (benchmarks.studies.predefined_time).
PREDEFINED_TIME_SEED = 4004

ALL = {
    "EVAL_SEED": EVAL_SEED, "TUNE_SEED": TUNE_SEED, "RL_TRAIN_SEED": RL_TRAIN_SEED,
    "RL_CHECK_SEED": RL_CHECK_SEED, "GP_TRAIN_SEED": GP_TRAIN_SEED, "GP_VALID_SEED": GP_VALID_SEED,
    "APF_CHECK_SEED": APF_CHECK_SEED,
    "PREDEFINED_TIME_SEED": PREDEFINED_TIME_SEED,
}
assert len(set(ALL.values())) == len(ALL)
