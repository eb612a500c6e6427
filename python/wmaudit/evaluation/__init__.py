"""The building blocks between banks and routers, which the stages of :mod:`wmaudit.pipeline`
compose and studies and benchmarks use directly: a protocol's banks as arrays with their frozen
features (:mod:`~wmaudit.evaluation.bank_data`), latents, predictor training rows and each
frozen model's calibrated consequences, decisions and regrets
(:mod:`~wmaudit.evaluation.model_views`), router rows and margin scores
(:mod:`~wmaudit.evaluation.interface_rows`), and model quality
(:mod:`~wmaudit.evaluation.quality`)."""
