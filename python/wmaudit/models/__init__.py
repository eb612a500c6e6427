"""Frozen world models: the Medium and Full latent predictors the audits compare."""
