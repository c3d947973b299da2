"""The engine (SPEC §2–7): tracks → traffic graphs → centrality → regularised polynomials →
SLE/SIE styles → per-agent features. Pure functions over polars tables and numpy arrays; it
imports nothing above ``stylepredict.tracks`` (no orchestration, no tracking, no models).

Modules, bottom to top: ``graph`` (edges per frame, accumulated neighbours), ``centrality``
(degree and closeness per agent and frame), ``regression`` (Tikhonov filters, condition
numbers), ``styles`` (SLE/SIE, weaving), ``noise`` (ε on centrality, σ on positions),
``features`` (``EngineParams``, ``run_engine``: the whole chain, and the per-agent table).
"""
