"""Campaigns: many `bws simulate` runs over axes of parameters, run as Dask tasks.

A campaign spec (TOML, :mod:`bws_mj.sweep.spec`) names a base scenario by the options of
``bws simulate`` and axes over any of those options or any :class:`bws_mj.params.ParamSet`
field (``section.field``); it expands into points, each a run description
(:class:`bws_mj.runspec.RunSpec`, made from its options by :mod:`bws_mj.sweep.options`)
with a derived seed and a key (the hash of that description). :mod:`bws_mj.sweep.point` runs one
point (on a Dask worker, or in this process); :mod:`bws_mj.sweep.table` keeps the results
(a journal appended as points finish, and ``results.parquet`` / ``results.csv`` from it);
:mod:`bws_mj.sweep.execute` runs the points on a Dask cluster; :mod:`bws_mj.sweep.report`
plots them.

The package sits on its own floor below the command line (docs/architecture.md): it reads
a point's options without the command line's parser, into the description `bws simulate`
makes of the same options, with the same design check (:mod:`bws_mj.rundesign`).
"""
