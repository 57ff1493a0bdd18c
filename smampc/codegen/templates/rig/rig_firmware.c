/*
 * rig_firmware.c -- the device side of the smampc rig protocol (version 1). Malloc-free: all
 * state is in one static struct.
 *
 * Two builds from this file:
 *   I/O only (default): the host runs the controller (smampc run --rig serial:PORT); the
 *     device answers READ with a MEASUREMENT and applies COMMANDs (current in A or PWM duty);
 *   -DRIG_WITH_CONTROLLER: the generated controller runs here (smampc.h / smampc.c of
 *     `smampc codegen`); SAMPLE (y in mm and the reference preview) is answered by CONTROL
 *     (the command, computed and applied on the device). This is the hardware-in-the-loop
 *     build (smampc hil).
 *
 * Safety: after the first valid frame, a link silent for RIG_LINK_TIMEOUT_MS cuts the current
 * (drive 0) by itself and reports it (RIG_MF_CUT) in the next reply; BYE and a closed link cut
 * it too. Every command is clamped into [0, i_max] (current) or [0, 1] (duty); a non-finite one
 * gives 0.
 */
#include <math.h>
#include <string.h>

#include "rig_hal.h"
#include "rig_protocol.h"
#ifdef RIG_WITH_CONTROLLER
#include "smampc.h"
#endif

#ifndef RIG_LINK_TIMEOUT_MS
#define RIG_LINK_TIMEOUT_MS 250u
#endif
#ifndef RIG_FIRMWARE_NAME
#ifdef RIG_WITH_CONTROLLER
#define RIG_FIRMWARE_NAME "smampc-ctrl"
#else
#define RIG_FIRMWARE_NAME "smampc-io"
#endif
#endif
#ifndef RIG_DT_US
#define RIG_DT_US 100000u
#endif
#ifndef RIG_ADC_BITS
#define RIG_ADC_BITS 12u
#endif

static struct {
  rig_parser parser;
  rig_frame frame;
  uint8_t out[RIG_MAX_FRAME];
  uint8_t reply[RIG_MAX_PAYLOAD];
  uint8_t ack;          /* sequence number of the request being answered */
  int have_seq;         /* a request has been seen */
  uint8_t expect;       /* next expected request sequence number */
  uint32_t lost;        /* requests missing from the sequence */
  uint32_t last_rx_us;  /* time of the last valid frame */
  int armed;            /* the link watchdog runs once a valid frame arrived */
  int cut_pending;      /* the watchdog cut the current; reported in the next reply */
  double applied;       /* current applied now, A */
#ifdef RIG_WITH_CONTROLLER
  smampc_state ctl;
  double w[SMAMPC_NW > 0 ? SMAMPC_NW : 1];
#endif
} fw;

static void send(uint8_t type, uint8_t len) {
  size_t n = rig_encode(fw.out, type, fw.ack, fw.reply, len);
  rig_hal_write(fw.out, (unsigned)n);
}

static void send_error(uint8_t ack, uint8_t code) {
  fw.reply[0] = ack;
  fw.reply[1] = code;
  send(RIG_ERROR, 2);
}

static double drive(int mode, double value, int *clamped) {
  double hi = (mode == RIG_MODE_PWM) ? 1.0 : rig_hal_i_max();
  double v = value;
  *clamped = 0;
  if (!(v == v) || v > 1e300 || v < -1e300) { /* NaN or infinite: no current */
    v = 0.0;
    *clamped = 1;
  } else if (v < 0.0) {
    v = 0.0;
    *clamped = 1;
  } else if (v > hi) {
    v = hi;
    *clamped = 1;
  }
  fw.applied = rig_hal_drive(mode, v);
  return fw.applied;
}

static void reply_measurement(uint8_t ack, unsigned extra_flags) {
  uint16_t adc = 0;
  double mm = NAN, ohm = NAN, applied = NAN;
  unsigned flags = rig_hal_sense(&adc, &mm, &ohm, &applied) | extra_flags;
  if (fw.cut_pending) flags |= RIG_MF_CUT;
  fw.cut_pending = 0;
  fw.reply[0] = ack;
  fw.reply[1] = (uint8_t)flags;
  rig_put_u16(&fw.reply[2], adc);
  rig_put_u32(&fw.reply[4], rig_hal_time_us());
  rig_put_f64(&fw.reply[8], mm);
  rig_put_f64(&fw.reply[16], ohm);
  rig_put_f64(&fw.reply[24], applied);
  send(RIG_MEASUREMENT, RIG_MEASUREMENT_LEN);
}

static void track_sequence(uint8_t seq) {
  if (fw.have_seq && seq != fw.expect) fw.lost += (uint8_t)(seq - fw.expect);
  fw.have_seq = 1;
  fw.expect = (uint8_t)(seq + 1u);
}

/* returns 1 when the firmware should stop */
static int handle(const rig_frame *f) {
  const uint8_t ack = f->seq;
  int clamped = 0;
  fw.ack = f->seq;
  track_sequence(f->seq);
  switch (f->type) {
  case RIG_HELLO: {
    const char name[16] = RIG_FIRMWARE_NAME;
    memset(fw.reply, 0, RIG_HELLO_ACK_LEN);
    fw.reply[0] = (uint8_t)RIG_PROTOCOL_VERSION;
#ifdef RIG_WITH_CONTROLLER
    fw.reply[1] = RIG_ROLE_CONTROLLER;
    rig_put_u16(&fw.reply[2], (uint16_t)SMAMPC_NW);
#else
    fw.reply[1] = RIG_ROLE_IO;
    rig_put_u16(&fw.reply[2], 0u);
#endif
    rig_put_u32(&fw.reply[4], (uint32_t)RIG_LINK_TIMEOUT_MS);
    rig_put_u16(&fw.reply[8], (uint16_t)RIG_ADC_BITS);
    fw.reply[10] = 0x03u; /* modes: current and PWM */
    rig_put_f64(&fw.reply[12], rig_hal_i_max());
    memcpy(&fw.reply[20], name, 16);
    rig_put_u32(&fw.reply[36], (uint32_t)RIG_DT_US);
    send(RIG_HELLO_ACK, RIG_HELLO_ACK_LEN);
    return 0;
  }
  case RIG_COMMAND:
    if (f->len != 9u || (f->payload[0] != RIG_MODE_CURRENT && f->payload[0] != RIG_MODE_PWM)) {
      drive(RIG_MODE_CURRENT, 0.0, &clamped);
      send_error(ack, RIG_ERR_VALUE);
      return 0;
    }
    drive(f->payload[0], rig_get_f64(&f->payload[1]), &clamped);
    reply_measurement(ack, clamped ? RIG_MF_CLAMPED : 0u);
    return 0;
  case RIG_READ:
    reply_measurement(ack, 0u);
    return 0;
  case RIG_HEARTBEAT:
    fw.reply[0] = ack;
    fw.reply[1] = (uint8_t)(fw.cut_pending ? RIG_MF_CUT : 0u);
    rig_put_u32(&fw.reply[2], rig_hal_time_us());
    rig_put_u32(&fw.reply[6], fw.parser.crc_errors);
    rig_put_u32(&fw.reply[10], fw.lost);
    rig_put_u32(&fw.reply[14], fw.parser.frames);
    send(RIG_HEARTBEAT_ACK, RIG_HEARTBEAT_ACK_LEN);
    return 0;
#ifdef RIG_WITH_CONTROLLER
  case RIG_SAMPLE: {
    double y, u;
    uint32_t t0, t1;
    int i, n;
    if (f->len < 9u) {
      send_error(ack, RIG_ERR_LENGTH);
      return 0;
    }
    n = f->payload[8];
    if (n != SMAMPC_NW || f->len != 9u + 8u * (unsigned)n) {
      drive(RIG_MODE_CURRENT, 0.0, &clamped);
      send_error(ack, RIG_ERR_VALUE);
      return 0;
    }
    y = rig_get_f64(&f->payload[0]);
    for (i = 0; i < n; ++i) fw.w[i] = rig_get_f64(&f->payload[9 + 8 * i]);
    t0 = rig_hal_time_us();
    u = smampc_step(&fw.ctl, y, fw.w);
    t1 = rig_hal_time_us();
    drive(RIG_MODE_CURRENT, u, &clamped);
    fw.reply[0] = ack;
    fw.reply[1] = (uint8_t)(smampc_status(&fw.ctl) & 0xFF);
    rig_put_u32(&fw.reply[2], t1);
    rig_put_u32(&fw.reply[6], (uint32_t)(t1 - t0));
    rig_put_f64(&fw.reply[10], u);
    fw.reply[18] = (uint8_t)(fw.cut_pending ? 1u : 0u);
    fw.cut_pending = 0;
    send(RIG_CONTROL, RIG_CONTROL_LEN);
    return 0;
  }
#endif
  case RIG_BYE:
    drive(RIG_MODE_CURRENT, 0.0, &clamped);
    fw.reply[0] = ack;
    send(RIG_BYE_ACK, 1);
    return 1;
  default:
    send_error(ack, RIG_ERR_TYPE);
    return 0;
  }
}

int rig_firmware_run(void);

int rig_firmware_run(void) {
  int clamped = 0;
  rig_parser_init(&fw.parser);
  drive(RIG_MODE_CURRENT, 0.0, &clamped);
#ifdef RIG_WITH_CONTROLLER
  if (smampc_init(&fw.ctl, NULL) != SMAMPC_OK) return 3;
#endif
  for (;;) {
    uint8_t b;
    int r = rig_hal_read_byte(&b);
    if (r < 0) break; /* link closed */
    if (r > 0 && rig_parser_push(&fw.parser, b, &fw.frame)) {
      fw.last_rx_us = rig_hal_time_us();
      fw.armed = 1;
      if (handle(&fw.frame)) return 0;
    }
    if (fw.armed && (uint32_t)(rig_hal_time_us() - fw.last_rx_us) >
                        (uint32_t)RIG_LINK_TIMEOUT_MS * 1000u) {
      drive(RIG_MODE_CURRENT, 0.0, &clamped); /* silent link: cut the current */
      fw.cut_pending = 1;
      fw.armed = 0; /* until the next valid frame */
    }
  }
  drive(RIG_MODE_CURRENT, 0.0, &clamped);
  return 0;
}

int main(int argc, char **argv) {
  if (rig_hal_init(argc, argv) != 0) return 2;
  return rig_firmware_run();
}
