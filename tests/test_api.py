"""The curated public API is documented."""

import inspect

import zspuffin


def test_every_public_name_has_a_docstring_of_its_own():
    for name in zspuffin.__all__:
        obj = getattr(zspuffin, name)
        doc = inspect.getdoc(obj) or ""
        assert doc and not doc.startswith(f"{name}("), f"{name} has no docstring"


def test_every_public_function_names_its_arguments_in_its_signature():
    for name in zspuffin.__all__:
        obj = getattr(zspuffin, name)
        if inspect.isfunction(obj):
            params = inspect.signature(obj).parameters
            assert all(p.kind is not p.VAR_KEYWORD for p in params.values()), f"{name} takes **kwargs"
