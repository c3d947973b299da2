"""Prefect flows and deployments over ``stylepredict.pipeline`` (task wiring, no logic).

This folder is not installed with the package: the CLI (``stylepredict.commands.flows``) loads
it by path under the name ``stylepredict_flows`` (so it cannot collide with another ``flows``
package), and Prefect loads its files as deployment entrypoints (``flows/nightly.py:nightly_flow``
from the repository root). Modules import each other relatively, so both ways work.

``settings`` is imported first: it sets Prefect's defaults for an embedded run unless the
environment already says otherwise.
"""

from . import settings as settings
