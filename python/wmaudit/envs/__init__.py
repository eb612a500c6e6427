"""Exact-reset environments: the protocol every simulator backend implements."""

from wmaudit.envs.base import ExactResetEnv

__all__ = ["ExactResetEnv"]
