//! Every actor of the daemon, the typed bus they talk over and the supervisor that runs them.
