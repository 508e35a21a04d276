"""The constraint groups of the minimum-time problem, eq. (24)-(26), in the order of every
table of them (:class:`~gdmp_jax.min_time.Limits`, the ratios of a
:class:`~gdmp_jax.min_time.MinTimePhase`). A module without JAX: the figures read it in a
process that never imports JAX (:mod:`gdmp_jax.cli._figures`)."""

CONSTRAINTS = ("sdot", "sddot", "sdddot", "task_v", "task_a", "joint_v", "joint_a", "joint_torque")
