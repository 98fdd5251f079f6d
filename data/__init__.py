"""The bundled scans, CAD mesh, labels and MFCM template, installed as the package ``mooring_stack_data``
so that an installed ``mooring-plan`` finds them (see :mod:`configkit.resources` and ``README.md`` here)."""
