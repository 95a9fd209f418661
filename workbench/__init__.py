"""The X-Y table: physics, simulation, identification, design. numpy, scipy and numba only, no I/O libraries."""
