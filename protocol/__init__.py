"""What crosses a wire and what everyone agrees on.

Message schemas, key expressions, deployment configuration, carpet and floor
geometry, pose estimators and codecs. Pure: no I/O, no threads.
"""
