"""jaxskills: intrinsically motivated option discovery (DIAYN, VIC, VALOR) in JAX."""
__version__ = "0.1.0"
