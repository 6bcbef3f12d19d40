"""C code generation for the 1 ms controllers: ``python -m codegen``.

``codegen.generate`` turns ``design.control_law.build(params, kind)`` into C with
CasADi's CodeGenerator and wraps it in a small hand-written API (templates in
``codegen/templates``); ``codegen.build`` compiles it with the strict flags into
``build/<compiler>/``.
"""
