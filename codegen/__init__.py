"""C code generation for the 1 ms controllers: ``python -m codegen``.

``codegen.generate`` turns ``design.control_law.build(params, kind)`` into C with
the project's MISRA C emitter (``codegen.emit``, via ``codegen.kernels``) and wraps it
in a small hand-written API (templates in ``codegen/templates``); ``codegen.build``
compiles it with the strict flags into ``build/<compiler>/``.
"""
