"""The online session in plain C (``gbrom_session.c`` over the C core): its export and its ctypes binding."""
