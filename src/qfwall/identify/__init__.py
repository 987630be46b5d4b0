"""qfwall.identify: the continuum parameters from the lattice (thesis chapter 5 §2).

Rooms:

* :mod:`~qfwall.identify.energy` - energy equivalences (eq. 5.3-5.6), ``G_F``;
* :mod:`~qfwall.identify.statistics` - mean/cv/correlation, normal/Weibull/log-normal fits
  with their Kolmogorov-Smirnov goodness of fit (table 5.1, fig. 5.4);
* :mod:`~qfwall.identify.continuum` - the continuum side: one material point driven by
  :mod:`qfwall.material`'s drivers along each lattice test;
* :mod:`~qfwall.identify.inverse` - the inverse analyses (scipy.optimize) with residuals;
* :mod:`~qfwall.identify.chain` - the chain from lattice records to identified values;
* :mod:`~qfwall.identify.lattice_runs` - the lattice campaigns feeding the chain;
* :mod:`~qfwall.identify.paramfile` - ``parameters.toml`` (a ``[material]`` table that
  ``qfwall run`` accepts verbatim, plus the statistics behind each value);
* :mod:`~qfwall.identify.report` - ``report/report.md`` and its figures.
"""
