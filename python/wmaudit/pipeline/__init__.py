"""``wmaudit run``: a declared protocol end to end, stage by stage (develop → seal → audit →
infer → report → release)."""

STAGES = ("develop", "seal", "audit", "infer", "report", "release")
