"""Native vector envs: N environments whose physics advances in one ``mujoco.rollout`` call per control step, with
the task maths batched over the envs (``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``).
"""
