/*
 * rig_protocol.h -- the smampc rig protocol, version 1: framing, CRC-16, message layouts.
 * Malloc-free, C99, no global state (the parser state is caller-owned).
 *
 * Frame (all multi-byte fields little-endian):
 *   0xA5 0x5A | version (1) | type | seq | len | payload[len] | crc16 (2 bytes, LE)
 * crc16 = CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over
 * version, type, seq, len and the payload. len <= RIG_MAX_PAYLOAD.
 *
 * Requests carry the host's sequence number (0..255, +1 per request, wrapping); every reply
 * carries the sequence number of the request it answers in its seq field (MEASUREMENT,
 * CONTROL, HEARTBEAT_ACK, BYE_ACK and ERROR repeat it as their first payload byte), so the
 * host can drop stale or reordered replies; the device counts gaps in the request sequence
 * (lost frames). See the README section "On your rig".
 */
#ifndef SMAMPC_RIG_PROTOCOL_H
#define SMAMPC_RIG_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define RIG_PROTOCOL_VERSION 1u
#define RIG_SYNC0 0xA5u
#define RIG_SYNC1 0x5Au
#define RIG_MAX_PAYLOAD 200u
#define RIG_HEADER 6u /* sync0 sync1 version type seq len */
#define RIG_MAX_FRAME (RIG_HEADER + RIG_MAX_PAYLOAD + 2u)

/* message types: requests (host -> device) and replies (device -> host, request | 0x80) */
enum rig_type {
  RIG_HELLO = 0x01,     /* -> HELLO_ACK */
  RIG_COMMAND = 0x02,   /* u8 mode, f64 value -> MEASUREMENT */
  RIG_SAMPLE = 0x03,    /* f64 y_mm, u8 n, f64 w[n] -> CONTROL (controller firmware) */
  RIG_HEARTBEAT = 0x04, /* (empty) -> HEARTBEAT_ACK */
  RIG_READ = 0x05,      /* (empty) -> MEASUREMENT */
  RIG_BYE = 0x06,       /* (empty) -> BYE_ACK, then the device cuts the current and stops */
  RIG_HELLO_ACK = 0x81,
  RIG_MEASUREMENT = 0x82,
  RIG_CONTROL = 0x83,
  RIG_HEARTBEAT_ACK = 0x84,
  RIG_BYE_ACK = 0x86,
  RIG_ERROR = 0x7F /* u8 ack, u8 code */
};

enum rig_role { RIG_ROLE_IO = 1, RIG_ROLE_CONTROLLER = 2 };
enum rig_mode { RIG_MODE_CURRENT = 0, RIG_MODE_PWM = 1 };
enum rig_error_code {
  RIG_ERR_VERSION = 2,
  RIG_ERR_TYPE = 3,
  RIG_ERR_LENGTH = 4,
  RIG_ERR_VALUE = 5
};
/* MEASUREMENT flags */
#define RIG_MF_ADC 0x01u        /* adc_code valid */
#define RIG_MF_MM 0x02u         /* y_mm valid */
#define RIG_MF_RESISTANCE 0x04u /* resistance valid */
#define RIG_MF_CUT 0x08u        /* the link watchdog has cut the current since the last reply */
#define RIG_MF_CLAMPED 0x10u    /* the command was outside the drive's range */

/* payload sizes */
#define RIG_HELLO_ACK_LEN 40u   /* u8 ver,u8 role,u16 nw,u32 timeout_ms,u16 adc_bits,u8 modes,u8 0,f64 i_max,char name[16],u32 dt_us */
#define RIG_MEASUREMENT_LEN 32u /* u8 ack,u8 flags,u16 adc,u32 t_us,f64 y,f64 ohm,f64 applied */
#define RIG_CONTROL_LEN 19u     /* u8 ack,u8 status,u32 t_us,u32 compute_us,f64 u,u8 cut */
#define RIG_HEARTBEAT_ACK_LEN 18u /* u8 ack,u8 flags,u32 t_us,u32 crc_errors,u32 lost,u32 frames */

typedef struct {
  uint8_t type, seq, len;
  uint8_t payload[RIG_MAX_PAYLOAD];
} rig_frame;

typedef struct {
  int state;           /* 0: sync0, 1: sync1, 2..: header, payload, crc */
  unsigned pos;        /* bytes of the current frame stored in buf */
  uint8_t buf[RIG_MAX_FRAME];
  uint32_t crc_errors; /* frames dropped for a bad CRC */
  uint32_t bad_version, oversize, frames;
} rig_parser;

uint16_t rig_crc16(const uint8_t *data, size_t n);
void rig_parser_init(rig_parser *p);
/* Feed one byte; returns 1 and fills *out when it completes a valid frame, else 0. */
int rig_parser_push(rig_parser *p, uint8_t byte, rig_frame *out);
/* Encode a frame into buf (size >= RIG_HEADER + len + 2); returns its length, 0 if len is too
 * large. */
size_t rig_encode(uint8_t *buf, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len);

void rig_put_u16(uint8_t *b, uint16_t v);
void rig_put_u32(uint8_t *b, uint32_t v);
void rig_put_f64(uint8_t *b, double v);
uint16_t rig_get_u16(const uint8_t *b);
uint32_t rig_get_u32(const uint8_t *b);
double rig_get_f64(const uint8_t *b);

#endif /* SMAMPC_RIG_PROTOCOL_H */
