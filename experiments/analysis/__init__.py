"""Diagnosis tools: what a saved run or population did, and why (docs/findings.md)."""
