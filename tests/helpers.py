"""Test helpers."""


def collect_one_rollout(model):
    """Set the model up for learning and fill its rollout buffer once, without training."""
    model._setup_learn(10**6, None)
    model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    return model
