"""Compiled kernels of the engine: pure functions of (constants, state, inputs) that write
their outputs in place. One module per concept; each declares the record types it reads.
They know nothing of files, pydantic or the GUI (see :mod:`rehab_app.engine.jit`)."""
