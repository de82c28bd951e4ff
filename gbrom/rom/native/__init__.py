"""The compiled core of the h-ROM: ``gbrom_core.c`` (C99: reduced rhs/Jacobian, BDF/NDF with dense LU, contact, state
as bytes), ``export.py`` (the flat binary layout it reads, ``docs/native_core.md``) and ``binding.py`` (build on first
use, ctypes, the NumPy fallback). It sits below the online session so that ``HyperReducedModel.simulate`` can use it.
"""
