"""mudeca.bias: relative-bias registration -- estimate and compensate the radars' biases.

- ``model``: the linearised pair model ``B = A X + V`` (the paper's eqs. 13-16);
- ``alignment``: time alignment of asynchronous radars' plots of one target;
- ``solve``: the batch least-squares solve of eq. 17 (LS, GLS, iterated);
- ``protocol``: what the loop feeds an estimator and asks of it (``BiasEstimator``);
- ``least_squares``, ``recursive``, ``augmented``: the estimators ``ls``/``gls``/``sliding``,
  ``rls`` and ``ekf``; ``registry`` builds one by name; ``labelled`` runs one on plots
  already associated;
- ``relative``: the estimate (value, covariance, what the data determine);
- ``crlb``: the Cramér-Rao bound and consistency checks;
- ``fusion``: compensated plot fusion and the paper's dynamic weighted baseline;
- ``loop``: the μ-DECA closed loop (Fig. 1), composing tracker, associator and estimator.
"""
