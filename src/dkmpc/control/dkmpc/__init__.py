"""DK-MPC: the linear MPC in the deep Koopman model's latent space.

``latent_config`` (the settings), ``encoder`` (state and references into the latent space),
``frame`` (the heading frame), ``condensed`` (the condensed QP), ``constraints`` and ``shaping``
(soft state limits, the governor, the envelope), ``qp`` (DAQP and OSQP), ``obstacle_qp`` (keep-out
rows), ``feedforward`` (the rotor feed-forward), ``latent_mpc`` (the controller), ``lean_step``,
``lean_kernel`` and ``general_kernels`` (its fast paths).
"""
