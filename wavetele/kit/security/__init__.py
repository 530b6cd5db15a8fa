"""The secure profile: certificates for Zenoh's mutual TLS and the router's access control (docs/security.md)."""
