//! The publish-subscribe services that stream (telemetry, the data
//! recorder's rows), made one way.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use protocol::iox::TransportError;

/// A stream's service (its subscriber count) and its one publisher.
pub type Stream<T> = (PortFactory<ipc::Service, T, ()>, Publisher<ipc::Service, T, ()>);

/// The service and publisher of a stream whose batches a full subscriber
/// buffer does not take (the subscriber sees the gap in their sequence):
/// the publisher never blocks, and none is delivered twice.
pub fn discarding_service<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    buffer: usize,
    subscribers: usize,
    what: &str,
) -> Result<Stream<T>, TransportError> {
    let service = node
        .service_builder(name)
        .publish_subscribe::<T>()
        .enable_safe_overflow(false)
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .max_subscribers(subscribers)
        .max_publishers(1)
        .create()
        .map_err(|e| TransportError::new(what, e))?;
    let publisher = service
        .publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| TransportError::new(format!("{what}: its publisher"), e))?;
    Ok((service, publisher))
}
