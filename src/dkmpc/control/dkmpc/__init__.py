"""DK-MPC: the linear MPC in the deep Koopman model's latent space.

``latent_config`` (the settings), ``encoder`` (state and references into the latent space),
``frame`` (the heading frame), ``condensed`` (the condensed QP), ``constraints`` and ``shaping``
(soft state limits, the governor, the envelope), ``qp`` (DAQP and OSQP), ``obstacle_qp`` (keep-out
rows), ``feedforward`` (the rotor feed-forward), ``latent_mpc`` (the controller, the reference of the
exported C step), ``step_data`` (its step without obstacles as maps of one vector: what the C export
reads), ``info`` (``control info``).
"""
