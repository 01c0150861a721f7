"""Click sub-commands of ``sttrack``; each module is imported only when its command runs."""
