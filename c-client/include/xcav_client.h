/* The xcav client library for C (libxcav_c.a: `cargo build --release -p xcav-c`).
 * Generated from c-client/src by cbindgen; do not edit: run
 * `UPDATE_HEADER=1 cargo test -p xcav-c --test header`. The message structs are
 * those of xcav.h (shm-types/include). */

#ifndef XCAV_CLIENT_H
#define XCAV_CLIENT_H

#include <stddef.h>
#include <stdint.h>

/**
 * Success; for a receive, a message was written to the caller's buffer.
 */
#define XCAV_OK 0

/**
 * A receive found no message (nothing buffered, or the wait timed out).
 */
#define XCAV_NO_MESSAGE 1

/**
 * An argument was unusable: a null pointer, text that is not UTF-8, a topic the contract does
 * not have, a buffer whose size is not the topic's payload size.
 */
#define XCAV_ERR_ARGUMENT -1

/**
 * iceoryx2 refused: the domain, the node, a service with other settings, a send or a receive.
 */
#define XCAV_ERR_IPC -2

/**
 * A node in a stack's domain; subscribers and publishers are made from it.
 */
typedef struct xcav_node xcav_node;

/**
 * A publisher on one topic; each send also wakes the topic's sleeping subscribers.
 */
typedef struct xcav_publisher xcav_publisher;

/**
 * A subscriber on one topic, with the event listener it sleeps on.
 */
typedef struct xcav_subscriber xcav_subscriber;

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

/**
 * What the last failed call of this thread reported: it names the topic, the setting or the
 * argument. Empty before any failure. Valid until this thread's next failing call.
 */
const char *xcav_last_error(void);

/**
 * Joins the domain `domain` (the stack's `--domain`, or `$XCAV_DOMAIN`) as the node `name`
 * and writes the node to `*out`. The library installs no signal handlers: Ctrl-C is the
 * program's own.
 *
 * # Safety
 * `domain` and `name` are NUL-terminated strings; `out` points to writable storage.
 */
int xcav_node_create(const char *domain, const char *name, struct xcav_node **out);

/**
 * Leaves the domain. Its subscribers and publishers own what they use, so they may be dropped
 * before or after it. Null is ignored.
 *
 * # Safety
 * `node` is null or came from [`xcav_node_create`] and is not used afterwards.
 */
void xcav_node_drop(struct xcav_node *node);

/**
 * Nanoseconds on CLOCK_MONOTONIC: the clock of every header stamp (`t_origin_ns`, …).
 */
uint64_t xcav_now_ns(void);

/**
 * Opens `topic` with the contract's settings (creating it with them when the stack has not
 * started yet) and writes a publisher to `*out`. A topic with one publisher (a cylinder's
 * commands) refuses a second one: `XCAV_ERR_IPC`, naming the service.
 *
 * # Safety
 * `node` came from `xcav_node_create`; `topic` is a NUL-terminated string; `out` points to
 * writable storage.
 */
int xcav_publisher_create(const struct xcav_node *node,
                          const char *topic,
                          struct xcav_publisher **out);

/**
 * Publishes the message in `msg` (`size` bytes: the topic's struct of `xcav.h`). The library
 * stamps the header's `seq` (per publisher, from 0) and `t_pub_ns`; `tick`, `t_origin_ns`
 * and `t_recv_ns` are the caller's, as the contract says.
 *
 * # Safety
 * `publisher` came from [`xcav_publisher_create`]; `msg` points to `size` readable bytes.
 */
int xcav_publisher_publish(struct xcav_publisher *publisher, const void *msg, size_t size);

/**
 * Closes the publisher. Null is ignored.
 *
 * # Safety
 * `publisher` is null or came from [`xcav_publisher_create`] and is not used afterwards.
 */
void xcav_publisher_drop(struct xcav_publisher *publisher);

/**
 * Opens `topic` (for example `xcav/plant/state`) with the contract's settings — creating it
 * with them when the stack has not started yet — and writes a subscriber to `*out`. A late
 * subscriber first receives the newest message (history 1).
 *
 * # Safety
 * `node` came from `xcav_node_create`; `topic` is a NUL-terminated string; `out` points to
 * writable storage.
 */
int xcav_subscriber_create(const struct xcav_node *node,
                           const char *topic,
                           struct xcav_subscriber **out);

/**
 * The oldest buffered message into `msg` (`size` bytes: the topic's struct of `xcav.h`, for
 * example `sizeof(xcav_PlantState)`): [`XCAV_OK`] when one was written, [`XCAV_NO_MESSAGE`]
 * when none is buffered. Never blocks.
 *
 * # Safety
 * `sub` came from [`xcav_subscriber_create`]; `msg` points to `size` writable bytes.
 */
int xcav_subscriber_receive(struct xcav_subscriber *sub, void *msg, size_t size);

/**
 * Like [`xcav_subscriber_receive`], but sleeps on the topic's event service until a message
 * arrives or `timeout_ns` nanoseconds pass ([`XCAV_NO_MESSAGE`]). It wakes at least every
 * 50 ms inside, so a long timeout costs nothing while waiting.
 *
 * # Safety
 * As for [`xcav_subscriber_receive`].
 */
int xcav_subscriber_wait(struct xcav_subscriber *sub, void *msg, size_t size, uint64_t timeout_ns);

/**
 * The payload size of the subscriber's topic in bytes (0 for a null subscriber).
 *
 * # Safety
 * `sub` is null or came from [`xcav_subscriber_create`].
 */
size_t xcav_subscriber_payload_size(const struct xcav_subscriber *sub);

/**
 * Messages lost so far: gaps in the publishers' sequence numbers, because this subscriber
 * fell more than 256 messages behind (0 for a null subscriber).
 *
 * # Safety
 * `sub` is null or came from [`xcav_subscriber_create`].
 */
uint64_t xcav_subscriber_lost(const struct xcav_subscriber *sub);

/**
 * Closes the subscriber. Null is ignored.
 *
 * # Safety
 * `sub` is null or came from [`xcav_subscriber_create`] and is not used afterwards.
 */
void xcav_subscriber_drop(struct xcav_subscriber *sub);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* XCAV_CLIENT_H */
