"""Data generation for p2v_jax: layouts and MuJoCo navigation rollouts."""
