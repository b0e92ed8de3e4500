"""Adapters between kneelab's runtime controller and real actuators' libraries.

Each adapter is an optional extra and is imported on its own, never by ``import kneelab``:

* :mod:`kneelab.hardware.osl`: the Open-Source Leg's ``opensourceleg`` library
  (``pip install 'kneelab[osl]'``; docs/osl.md).
"""
