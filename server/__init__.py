"""DITTO Studio server: FastAPI app (``server.main.create_app``), job backends, CLI commands."""

__version__ = "0.1.0"
__all__ = ["__version__"]
