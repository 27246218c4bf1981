"""Configuration files, decoded strictly: job settings (files) and the stack config (stack)."""
