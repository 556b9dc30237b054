"""A plug-in engine whose library is not installed: mbxval lists it as unavailable, with the
install command it declares, and never drops it silently."""
from mbxval.engines import Capabilities, Engine

__all__ = ["MissingLibraryEngine"]


class MissingLibraryEngine(Engine):
    """An engine on a library this machine lacks."""

    name = "demo-missing"
    capabilities = Capabilities(contact=("rigid",), integrators=("rk4",))
    install = "pip install mbxval-demo-missing-library"

    @classmethod
    def version(cls) -> str:
        import mbxval_demo_missing_library  # noqa: F401 -- not installed anywhere: ImportError
        return "never"

    def _simulate_impl(self, x0, t0, grid, t_end):
        raise NotImplementedError("the library is missing")
