"""The engines: one request model, one decision kernel, two ways of driving it.

* ``model``: the scenario's fixed parts and the arrays describing a batch of requests
  (benefit before proficiency, cost, context).
* ``kernel``: the one decision step (oracle, policy, reward, noise, proficiency) for
  R lanes with an availability mask.
* ``rows``: one run's ledger and trace columns from the kernel's records.
* ``lockstep``: study mode, a block of runs stepped together, one lane per run.
* ``tasks``: task mode, an event-driven world per policy driving one lane.
* ``choose``: which engine runs a scenario (the only place that chooses).
"""
