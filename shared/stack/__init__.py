"""The stack composed: the in-process runner, the trial driver, the launcher and bring-up."""
