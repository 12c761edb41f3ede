"""Harvest campaigns: thousands of seeded runs of one scenario, in parallel, into one table.

A campaign spec (``configs/campaigns/*.yaml``, :mod:`~canopies_drake.campaign.spec`) names a
base scenario, a number of runs, a root seed and the scenario fields to vary; run ``i``'s
parameters depend only on (seed, i). ``canopies-drake campaign SPEC --out DIR`` runs them on a
local process pool (:mod:`~canopies_drake.campaign.local`) or a Ray cluster
(:mod:`~canopies_drake.campaign.ray_engine`), each run in a worker
(:mod:`~canopies_drake.campaign.worker`), and the driver (:mod:`~canopies_drake.campaign.driver`)
records one flat row per run and writes ``DIR/results.parquet``, whose columns
:mod:`~canopies_drake.campaign.results` documents.

    from canopies_drake.campaign import load_campaign, read_results, run_campaign

    spec = load_campaign("smoke")
    run_campaign(spec, "campaigns/smoke", workers=2)
    table = read_results("campaigns/smoke")          # a pyarrow.Table; .to_pandas() if wanted
"""

from canopies_drake.campaign.driver import (
    CampaignInterrupted,
    CampaignOutcome,
    CampaignProgress,
    run_campaign,
)
from canopies_drake.campaign.results import (
    MACHINE_COLUMNS,
    RESULT_COLUMNS,
    read_results,
    schema,
)
from canopies_drake.campaign.spec import (
    Axis,
    CampaignSpec,
    load_campaign,
    run_overrides,
    run_parameters,
)

__all__ = [
    "MACHINE_COLUMNS",
    "RESULT_COLUMNS",
    "Axis",
    "CampaignInterrupted",
    "CampaignOutcome",
    "CampaignProgress",
    "CampaignSpec",
    "load_campaign",
    "read_results",
    "run_campaign",
    "run_overrides",
    "run_parameters",
    "schema",
]
