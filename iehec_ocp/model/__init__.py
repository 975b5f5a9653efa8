"""The model layer: the frozen :class:`~iehec_ocp.model.system.SystemModel`,
the netlist assembly (:class:`~iehec_ocp.model.netlist.Circuit`), the
component and load protocols, fluid (node) physics, smooth helpers and units."""
