"""Everything written once for every engine, one layer per subpackage.

``analysis`` (metrics, spectra, crosscheck, Table 1) <- ``runs`` (jobs, sweeps,
store, profiles) <- ``studies`` (sections, bifurcation, basins) <- ``report``,
``bench`` <- ``cli`` (one thin module per command).  Each imports only the ones
before it (and :mod:`mbxval.engines`, :mod:`mbxval.reference`).
"""
