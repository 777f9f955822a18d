"""Example neuroplan plugins (SPEC §10): ``pursuit``, a pure-pursuit planner that runs its own
loop, and ``trustconstr``, scipy's trust-constr as the horizon solver of Procedure 1."""

__version__ = "0.1.0"
