"""vtrl: policies on top of frozen representations, their training and evaluation.

* :mod:`vtrl.encoded_env` - the cell's observation as a policy sees it: z of a frozen encoder
  (EncodedObservation) or the privileged low-dimensional state (PrivilegedState, the upper bound);
* :mod:`vtrl.policy` - TRPO training (``vt train-policy``), checkpoints, resume, loading a policy;
* :mod:`vtrl.policy_card` - the policy's model card (README.md);
* :mod:`vtrl.evaluation` - rollouts and the paper's metrics (``vt eval``), video recording;
* :mod:`vtrl.bench` - ``vt bench policy``: the TRPO loop's steps/s next to the bare env's.
"""
