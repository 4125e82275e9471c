"""Modules that are also callable: ``ksb.measure(...)`` next to ``ksb.measure.MeasureConfig``.

``ksb.measure`` and ``ksb.shear`` are modules (the kernels) and also the
names of the documented API functions.  Python binds a submodule to its
package's attribute when it is imported, so whichever is imported last
would win; instead the module itself is made callable, forwarding to
:mod:`ksb.api`.
"""

import importlib
import sys
import types


class CallableModule(types.ModuleType):
    """A module whose call is ``ksb.api.<its API function>``."""

    _api_function = None

    def __call__(self, *args, **kwargs):
        api = importlib.import_module("ksb.api")
        return getattr(api, self._api_function)(*args, **kwargs)


def make_callable(module_name, function):
    """Make the module ``module_name`` call ``ksb.api.<function>``."""
    module = sys.modules[module_name]
    module.__class__ = CallableModule
    module._api_function = function
