"""Audits of logged outcomes: a user's table of per-query losses, latencies and router inputs
goes through the same develop → seal → audit → infer → report → release stages as a simulator
audit, and ``wmaudit verify`` re-audits its release like any other (``docs/bring-your-own.md``).
The protocol's form is :mod:`wmaudit.table_protocol` (which verification reads without this
package)."""
