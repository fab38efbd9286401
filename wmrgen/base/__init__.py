"""The base layer under both the generator (``derive/``) and the runtime (the rest of ``wmrgen``).

What both sides need and nothing else: the model file -- its expression language
(``expressions``), its schema and the reference written from it (``schema``), the validated
model (``spec``: ``ModelSpec`` and its parts, the structure hash) and the reader
(``reader``: ``load_model``), with its physical checks in ``model_checks`` and the condition
tables in ``conditions`` -- the error tree (``errors``), owned atomic writes (``owned``), the
C emitter for CasADi functions (``c_emit``), the cache folder (``cache``) and the version
(``version``).

The layering rule (tests/test_layers.py): modules here import nothing from ``wmrgen``
outside ``wmrgen.base`` and nothing from ``derive``; ``derive`` imports only this layer
of ``wmrgen``; the runtime imports ``derive`` only in the ``wmrgen derive`` command.
"""
