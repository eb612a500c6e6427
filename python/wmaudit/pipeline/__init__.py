"""``wmaudit run``: a declared protocol end to end, stage by stage (develop → seal → audit →
infer → report → release)."""

STAGES = ("develop", "seal", "audit", "infer", "report", "release")
#: Where develop writes the planning states' rows and their record (``[shards] planning_states``),
#: inside ``develop/``; ``wmaudit plan`` draws pseudo-audits from them.
PLANNING_ROWS = "planning/rows.parquet"
PLANNING_RECORD = "planning/planning.json"
