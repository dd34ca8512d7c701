"""Running policies on the true system and summarising the outcome."""
