"""Mechanical loads the cylinders drive: point masses (thesis section 7.1) and
the log crane (chapter 4), both implementing
:class:`~iehec_ocp.model.load.MechanicalLoad`."""
