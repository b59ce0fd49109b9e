"""gnc_sym: symbolic and optimisation-based design of guidance, navigation and control systems.

The engine is vehicle-independent; vehicles live in :mod:`gnc_sym.models`, the exam's reasoning in
:mod:`gnc_sym.derivations`.
"""
__version__ = "0.1.0"
