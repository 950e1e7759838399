"""Commissioning and condition monitoring.

* :mod:`presscontrol.ident.stroke`: the identification stroke (recipe ``identify:``, the excitation generator
  with its position guard);
* :mod:`presscontrol.ident.fit`: ``pressctl identify``: the simulator's equations fitted to a recorded stroke;
* :mod:`presscontrol.ident.monitor`: leakage and friction trends against the commissioning values.
"""
