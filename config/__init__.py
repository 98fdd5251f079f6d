"""The bundled site configuration (``mooring.toml``), installed as the package ``mooring_stack_config``
so that an installed ``mooring-plan`` finds it (see :mod:`configkit.resources`)."""
