"""FMU export (FMI 2.0, Model Exchange and Co-Simulation) of model files and their closed loops, and
the velocity PI as plain C for embedded targets.

Modules: :mod:`~iehec_ocp.apps.fmu.export` (the pipeline, ``export_fmu``),
:mod:`~iehec_ocp.apps.fmu.loops` (plant or closed loop), :mod:`~iehec_ocp.apps.fmu.variables`
(the FMI variables), :mod:`~iehec_ocp.apps.fmu.catalogue` (descriptions and provenance
comments of the model file), :mod:`~iehec_ocp.apps.fmu.fmi_units`, :mod:`~iehec_ocp.apps.fmu.description`
(``modelDescription.xml``), :mod:`~iehec_ocp.apps.fmu.codegen` (CasADi C code and the wrapper
templates), :mod:`~iehec_ocp.apps.fmu.build` (compiler, archive), :mod:`~iehec_ocp.apps.fmu.controller`
(plain-C velocity PI), :mod:`~iehec_ocp.apps.fmu.fmpy_run` (running an FMU in FMPy),
:mod:`~iehec_ocp.apps.fmu.cli` (``export-fmu``, ``export-controller``).  Kept free of imports so
that the command line can register its sub-commands cheaply.
"""
