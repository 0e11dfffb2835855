"""Benchmarks that print their figures (``detc bench ...``); ``viewer``: the browser viewer."""
