"""Prefect flows over the ``stylepredict`` library (thin: each task calls one plain function).

Import ``flows.settings`` first (every module here does): it sets Prefect's defaults for an
embedded run (temporary local server with a longer start-up timeout, no analytics, results
persisted under the data folder) unless the environment already says otherwise.
"""

from flows import settings as settings
