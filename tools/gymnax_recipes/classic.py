"""Fixture recipes for the classic-control tasks (float32 physics: compared to 1e-5)."""

from tools.gymnax_recipes import Recipe


def _mixed(pump):
    """A policy where even envs pump energy (``pump(state)`` -> actions, with a 1-in-4 random
    action) and odd envs act at random: the pumping envs reach the goal, the random ones the
    time limit."""

    def policy(key, t, obs, state, params):
        import jax
        import jax.numpy as jnp

        n = obs.shape[0]
        k_random, k_mix = jax.random.split(key)
        random = jax.random.randint(k_random, (n,), 0, 3)
        explore = jax.random.uniform(k_mix, (n,)) < 0.25
        pumping = (jnp.arange(n) % 2 == 0) & ~explore
        return jnp.where(pumping, pump(state), random).astype(jnp.int32)

    return policy


def _acrobot_pump(state):
    import jax.numpy as jnp

    # Torque along the second joint's swing adds energy.
    return jnp.where(state.velocity_2 > 0, 2, 0)


def _mountain_car_pump(state):
    import jax.numpy as jnp

    # Push the way the car moves: the swing grows until it crests the right hill.
    return jnp.where(state.velocity >= 0, 2, 0)


def _acrobot_noise(key_step, state, action, params):
    """Gymnax's per-step torque draw, keyed as ``Acrobot.step_env`` keys it."""
    import jax

    bound = params.torque_noise_max
    draw = jax.vmap(lambda k: jax.random.uniform(k, shape=(), minval=-bound, maxval=bound))(key_step)
    return {"torque_noise": draw}


_ACROBOT_PARAMS = {"dt": 0.1, "link_length_1": 0.8, "link_mass_1": 0.9, "link_mass_2": 1.5,
                   "link_com_pos_1": 0.4, "link_com_pos_2": 0.6, "link_moi": 1.2, "max_vel_1": 2.0,
                   "max_vel_2": 5.0}
_MOUNTAIN_CAR_PARAMS = {"force": 0.0015, "gravity": 0.002, "max_speed": 0.05, "goal_position": 0.4,
                        "goal_velocity": 0.01, "max_steps_in_episode": 150}

RECIPES = [
    Recipe("CartPole-v1", "CartPole-v1", num_envs=64, num_steps=150, atol=1e-5),
    # 510 steps: the random envs run into the 500-step limit, the pumping ones terminate.
    Recipe("Acrobot-v1", "Acrobot-v1", num_envs=16, num_steps=510, atol=1e-5,
           policy=_mixed(_acrobot_pump), noise=_acrobot_noise),
    Recipe("Acrobot-v1__torque_noise", "Acrobot-v1", num_envs=16, num_steps=150, seed=1, atol=1e-5,
           params={"torque_noise_max": 0.5}, port_kwargs={"torque_noise_max": 0.5},
           policy=_mixed(_acrobot_pump), noise=_acrobot_noise),
    Recipe("Acrobot-v1__gymnax0", "Acrobot-v1", num_envs=8, num_steps=510, seed=2, atol=1e-5,
           policy=_mixed(_acrobot_pump), noise=_acrobot_noise, gymnax_line="0.0"),
    # Other link constants and low velocity caps, so the clipping is exercised too.
    Recipe("Acrobot-v1__params", "Acrobot-v1", num_envs=16, num_steps=150, seed=3, atol=1e-5,
           params=_ACROBOT_PARAMS, port_kwargs=_ACROBOT_PARAMS, policy=_mixed(_acrobot_pump),
           noise=_acrobot_noise),
    Recipe("MountainCar-v0", "MountainCar-v0", num_envs=32, num_steps=420, atol=1e-5,
           policy=_mixed(_mountain_car_pump)),
    Recipe("MountainCar-v0__gymnax0", "MountainCar-v0", num_envs=16, num_steps=210, seed=2, atol=1e-5,
           policy=_mixed(_mountain_car_pump), gymnax_line="0.0"),
    Recipe("MountainCar-v0__params", "MountainCar-v0", num_envs=16, num_steps=210, seed=3, atol=1e-5,
           params=_MOUNTAIN_CAR_PARAMS, port_kwargs=_MOUNTAIN_CAR_PARAMS, policy=_mixed(_mountain_car_pump)),
]
