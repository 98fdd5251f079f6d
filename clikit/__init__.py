"""The command lines' shared conventions, below every layer (standard library only).

- :mod:`clikit.exits`: the exit codes every CLI of the stack returns (``ExitCode``).
- :mod:`clikit.outputs`: output files checked before any work and written atomically (``OutputFile``,
  ``Outputs``, ``OutputError``).
- :mod:`clikit.quote`: untrusted text quoted, clipped, in a one-sentence message (``clip``).
"""
