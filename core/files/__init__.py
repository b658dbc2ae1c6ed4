"""Files in and out: reading and validating TOML profiles (one problem per field), atomic
writes, and results as plain JSON values. The bottom layer, beside the errors.
"""
