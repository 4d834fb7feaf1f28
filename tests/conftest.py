import jax

jax.config.update("jax_enable_x64", True)


def central_gradient(f, p, *args, h: float = 1e-4):
    """Central differences of the scalar `f(p, *args)` in each component of the 1-D `p`
    (truncation O(h^2)); the reference the tests hold exact gradients to."""
    import jax.numpy as jnp
    import numpy as np

    out = []
    for k in range(p.size):
        e = jnp.zeros(p.size).at[k].set(h)
        out.append((float(f(p + e, *args)) - float(f(p - e, *args))) / (2 * h))
    return np.asarray(out)
