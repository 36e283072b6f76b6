import jaxskills  # noqa: F401  (its XLA defaults must be set before JAX starts a backend)
