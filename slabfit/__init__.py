"""slabfit: the application layer (CLI, web service, reports).

The science lives in the top-level packages ``renderer`` (light transport and
phase functions), ``acquisition`` (files to measurements), ``fitting`` and
``analysis``; this package only wires them to people.
"""

__version__ = "0.1.0"
