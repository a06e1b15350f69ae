"""The lowest layer: errors, frozen state, YAML checks, kinematics, frames, the operator's message,
Ctrl-C, real-time priority, parallel runs, provenance.
"""
