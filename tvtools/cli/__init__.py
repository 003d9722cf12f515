"""What every command shares (options, errors, exit codes, progress)."""
