"""Sphinx extension: numpydoc's docstring template compiled once per build, not once per docstring.

numpydoc 1.x (``docscrape_sphinx.get_doc_object``) makes a new Jinja environment, and so compiles
its template ``numpydoc_docstring.rst`` again, for every docstring and every signature it mangles:
about 2 000 compiles for this site, a fifth of the build's time without the notebooks (profiled,
docs/scaling.md "The test suite"). This extension gives numpydoc the same ``get_doc_object`` with
the template compiled once per builder; the text rendered is the same template's. When numpydoc's
function is not the one this was written against (another numpydoc), it is left alone.
"""
from __future__ import annotations

import inspect
import os


def _cached(ds):
    """``ds.get_doc_object`` with its template compiled once per builder (``ds``:
    ``numpydoc.docscrape_sphinx``)."""
    from jinja2 import FileSystemLoader
    from jinja2.sandbox import SandboxedEnvironment
    from sphinx.jinja2glue import BuiltinTemplateLoader

    templates = {}

    def get_doc_object(obj, what=None, doc=None, config=None, builder=None):
        if config is None:
            config = {}
        key = id(builder)
        if key not in templates:     # as numpydoc builds it, once
            dirs = [os.path.join(os.path.dirname(ds.__file__), "templates")]
            if builder is not None:
                loader = BuiltinTemplateLoader()
                loader.init(builder, dirs=dirs)
            else:
                loader = FileSystemLoader(dirs)
            templates[key] = SandboxedEnvironment(loader=loader).get_template(
                "numpydoc_docstring.rst")
        config["template"] = templates[key]
        return ds.get_doc_object_orig(obj, what=what, doc=doc, config=config,
                                      class_doc=ds.SphinxClassDoc,
                                      func_doc=ds.SphinxFunctionDoc, obj_doc=ds.SphinxObjDoc)

    get_doc_object.__doc__ = ds.get_doc_object.__doc__
    return get_doc_object


def _known(ds):
    """numpydoc's get_doc_object is the one written against (its source builds the template
    environment inside and hands it to get_doc_object_orig)."""
    try:
        src = inspect.getsource(ds.get_doc_object)
    except (OSError, TypeError):
        return False
    return (hasattr(ds, "get_doc_object_orig") and "SandboxedEnvironment(" in src
            and 'get_template("numpydoc_docstring.rst")' in src)


def setup(app):
    import numpydoc.docscrape_sphinx as ds
    import numpydoc.numpydoc as nn

    if _known(ds) and getattr(nn, "get_doc_object", None) is ds.get_doc_object:
        nn.get_doc_object = _cached(ds)      # numpydoc.numpydoc calls it by this name
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
