"""The results contract moved to :mod:`ledger.contract` (issue 27: a neutral package that
``mission`` and ``analysis`` both import). This name is the same module object, so that
code written against ``analysis.contract`` (notebooks, plugins) keeps importing."""

import sys

from ledger import contract

sys.modules[__name__] = contract
