"""PPO and SAC trained end to end in JAX (PureJaxRL / brax layout)."""
