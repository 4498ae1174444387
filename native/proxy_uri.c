/*
 * proxy_uri.c: the resource URI a host passes to fmi2Instantiate, turned into a local folder, and UTF-8 checks.
 *
 * FMI 2.0 passes fmuResourceLocation as a URI (RFC 3986); hosts write the file scheme in all of RFC 8089's forms:
 * file:///dir (fmpy, libcosim), file:/dir, file://localhost/dir, and percent-encode any byte they like (fmpy
 * encodes everything but letters, digits, "_.-~/"; non-ASCII names become %C3%BC ...). Some hosts do not
 * encode at all (a folder named "100%" then arrives as is), so a path that does not decode, or decodes to a
 * folder that does not exist, is tried as written too.
 */
#include "proxy.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

int valid_utf8(const char *text)
{
    const unsigned char *s = (const unsigned char *)text;
    while (*s) {
        unsigned c = *s++;
        int more;
        unsigned min, code;
        if (c < 0x80) continue;
        if (c >= 0xC2 && c <= 0xDF) more = 1, min = 0x80, code = c & 0x1F;
        else if (c >= 0xE0 && c <= 0xEF) more = 2, min = 0x800, code = c & 0x0F;
        else if (c >= 0xF0 && c <= 0xF4) more = 3, min = 0x10000, code = c & 0x07;
        else return 0;  /* a continuation byte first, C0/C1 (overlong), or F5..FF */
        for (; more; more--, s++) {
            if ((*s & 0xC0) != 0x80) return 0;  /* also stops at the terminating NUL */
            code = (code << 6) | (*s & 0x3F);
        }
        if (code < min || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF)) return 0;
    }
    return 1;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Percent-decode `in` into `out`; 0 if an escape is malformed, decodes to NUL, or `out` is too small. */
static int percent_decode(const char *in, char *out, size_t size)
{
    size_t n = 0;
    for (; *in; in++) {
        char c = *in;
        if (c == '%') {
            int hi = hex_value(in[1]), lo = hi < 0 ? -1 : hex_value(in[2]);
            if (lo < 0 || (hi == 0 && lo == 0)) return 0;
            c = (char)(16 * hi + lo);
            in += 2;
        }
        if (n + 1 >= size) return 0;
        out[n++] = c;
    }
    out[n] = '\0';
    return 1;
}

/* The path part of a file URI: after "file:" either "//" + authority (empty or localhost) + "/...", or "/...". */
static const char *file_uri_path(const char *uri, char *why, size_t why_size)
{
    if (strncasecmp(uri, "file:", 5) != 0) {
        snprintf(why, why_size, "the resource location \"%.200s\" is not a file: URI; pass the FMU's unzipped "
                 "resources folder as file:///absolute/path/resources", uri);
        return NULL;
    }
    const char *rest = uri + 5;
    if (rest[0] == '/' && rest[1] == '/') {
        const char *authority = rest + 2, *end = strchr(authority, '/');
        size_t length = end ? (size_t)(end - authority) : strlen(authority);
        if (!(length == 0 || (length == 9 && strncasecmp(authority, "localhost", 9) == 0))) {
            int shown = length > 200 ? 200 : (int)length;
            snprintf(why, why_size, "the resource location \"%.200s\" names the host \"%.*s\"; only local "
                     "folders can be loaded (file:///path or file://localhost/path)", uri, shown, authority);
            return NULL;
        }
        rest = end;
    }
    if (!rest || rest[0] != '/') {
        snprintf(why, why_size, "the resource location \"%.200s\" has no absolute path; pass "
                 "file:///absolute/path/resources", uri);
        return NULL;
    }
    return rest;
}

/* `candidate` made canonical into `path` if it is a readable folder. */
static int existing_folder(const char *candidate, char *path, size_t size)
{
    char resolved[PATH_MAX], probe[PATH_MAX + 8];
    if (!realpath(candidate, resolved)) return 0;
    snprintf(probe, sizeof probe, "%s/.", resolved);
    if (access(probe, R_OK | X_OK) != 0 || strlen(resolved) + 1 > size) return 0;
    memcpy(path, resolved, strlen(resolved) + 1);
    return 1;
}

int resource_folder(const char *uri, char *path, size_t path_size, char *why, size_t why_size)
{
    char decoded[PATH_MAX];
    if (!uri || !*uri) {
        snprintf(why, why_size, "no resource location given (fmuResourceLocation is %s); pass the URI of the "
                 "FMU's unzipped resources folder, file:///absolute/path/resources", uri ? "empty" : "NULL");
        return 0;
    }
    const char *raw = file_uri_path(uri, why, why_size);
    if (!raw) return 0;
    if (strlen(raw) >= PATH_MAX) {
        snprintf(why, why_size, "the resource location is longer than PATH_MAX (%d bytes)", PATH_MAX);
        return 0;
    }
    int decodes = percent_decode(raw, decoded, sizeof decoded);
    if ((decodes && existing_folder(decoded, path, path_size)) || existing_folder(raw, path, path_size))
        return 1;
    snprintf(why, why_size, "the resource location \"%.300s\" is not a readable folder (decoded: %.300s); pass "
             "the URI of the FMU's unzipped resources folder", uri, decodes ? decoded : "a malformed escape");
    return 0;
}
