/* rig_protocol.c -- framing, CRC-16/CCITT-FALSE and little-endian packing (see the header). */
#include "rig_protocol.h"

#include <string.h>

uint16_t rig_crc16(const uint8_t *data, size_t n) {
  uint16_t crc = 0xFFFFu;
  size_t i;
  int bit;
  for (i = 0; i < n; ++i) {
    crc = (uint16_t)(crc ^ ((uint16_t)data[i] << 8));
    for (bit = 0; bit < 8; ++bit)
      crc = (uint16_t)((crc & 0x8000u) ? (((unsigned)crc << 1) ^ 0x1021u) : ((unsigned)crc << 1));
  }
  return crc;
}

void rig_parser_init(rig_parser *p) { memset(p, 0, sizeof *p); }

int rig_parser_push(rig_parser *p, uint8_t byte, rig_frame *out) {
  switch (p->state) {
  case 0:
    if (byte == RIG_SYNC0) {
      p->buf[0] = byte;
      p->pos = 1;
      p->state = 1;
    }
    return 0;
  case 1:
    if (byte == RIG_SYNC1) {
      p->buf[1] = byte;
      p->pos = 2;
      p->state = 2;
    } else {
      p->state = (byte == RIG_SYNC0) ? 1 : 0;
    }
    return 0;
  default:
    break;
  }
  p->buf[p->pos++] = byte;
  if (p->pos == RIG_HEADER) {
    if (p->buf[2] != RIG_PROTOCOL_VERSION) {
      p->bad_version++;
      p->state = 0;
      return 0;
    }
    if (p->buf[5] > RIG_MAX_PAYLOAD) {
      p->oversize++;
      p->state = 0;
      return 0;
    }
  }
  if (p->pos >= RIG_HEADER && p->pos == RIG_HEADER + (unsigned)p->buf[5] + 2u) {
    unsigned len = p->buf[5];
    uint16_t got = rig_get_u16(&p->buf[RIG_HEADER + len]);
    p->state = 0;
    if (rig_crc16(&p->buf[2], 4u + len) != got) {
      p->crc_errors++;
      return 0;
    }
    out->type = p->buf[3];
    out->seq = p->buf[4];
    out->len = (uint8_t)len;
    memcpy(out->payload, &p->buf[RIG_HEADER], len);
    p->frames++;
    return 1;
  }
  return 0;
}

size_t rig_encode(uint8_t *buf, uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len) {
  if (len > RIG_MAX_PAYLOAD) return 0;
  buf[0] = RIG_SYNC0;
  buf[1] = RIG_SYNC1;
  buf[2] = RIG_PROTOCOL_VERSION;
  buf[3] = type;
  buf[4] = seq;
  buf[5] = len;
  if (len) memcpy(&buf[RIG_HEADER], payload, len);
  rig_put_u16(&buf[RIG_HEADER + len], rig_crc16(&buf[2], 4u + len));
  return RIG_HEADER + (size_t)len + 2u;
}

void rig_put_u16(uint8_t *b, uint16_t v) {
  b[0] = (uint8_t)(v & 0xFFu);
  b[1] = (uint8_t)(v >> 8);
}
void rig_put_u32(uint8_t *b, uint32_t v) {
  int i;
  for (i = 0; i < 4; ++i) b[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
}
void rig_put_f64(uint8_t *b, double v) {
  uint64_t u;
  int i;
  memcpy(&u, &v, sizeof u);
  for (i = 0; i < 8; ++i) b[i] = (uint8_t)((u >> (8 * i)) & 0xFFu);
}
uint16_t rig_get_u16(const uint8_t *b) { return (uint16_t)(b[0] | (b[1] << 8)); }
uint32_t rig_get_u32(const uint8_t *b) {
  return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}
double rig_get_f64(const uint8_t *b) {
  uint64_t u = 0;
  double v;
  int i;
  for (i = 0; i < 8; ++i) u |= (uint64_t)b[i] << (8 * i);
  memcpy(&v, &u, sizeof v);
  return v;
}
