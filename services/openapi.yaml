# Generated from the app by `python -m bakefarm_service.openapi` (a test checks it matches).
openapi: 3.1.0
info:
  title: bakefarm scheduler
  description: 'The bake farm''s scheduler: worker protocol (docs/protocol.md), bakes, blobs.'
  version: 0.1.0
paths:
  /api/v1/workers/register:
    post:
      tags:
      - workers
      summary: Register
      operationId: registerWorker
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/WorkerCreate'
        required: true
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/WorkerSession'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - HTTPBearer: []
  /api/v1/workers:
    get:
      tags:
      - workers
      summary: List Workers
      operationId: listWorkers
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/WorkerPublic'
                type: array
                title: Response Listworkers
  /api/v1/workers/{worker_id}/lease:
    post:
      tags:
      - workers
      summary: Lease
      operationId: leaseJob
      security:
      - HTTPBearer: []
      parameters:
      - name: worker_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Worker Id
      - name: wait
        in: query
        required: false
        schema:
          type: number
          maximum: 60
          minimum: 0
          description: long poll, seconds
          default: 0.0
          title: Wait
        description: long poll, seconds
      - name: max_jobs
        in: query
        required: false
        schema:
          type: integer
          maximum: 32
          minimum: 1
          description: take up to this many jobs of one bake, each with its own lease (the answer's `more`);
            for jobs of a fraction of a second
          default: 1
          title: Max Jobs
        description: take up to this many jobs of one bake, each with its own lease (the answer's `more`);
          for jobs of a fraction of a second
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/LeasePublic'
        '204':
          description: no job came within the wait
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/leases/{lease_id}/heartbeat:
    post:
      tags:
      - workers
      summary: Heartbeat
      operationId: heartbeat
      security:
      - HTTPBearer: []
      parameters:
      - name: lease_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Lease Id
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/HeartbeatCreate'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HeartbeatPublic'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such thing
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: 'the worker no longer holds the lease: drop the job'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/leases/heartbeat:
    post:
      tags:
      - workers
      summary: Heartbeat Leases
      description: 'Extend several of the caller''s leases at once; each answered on its own (a lease
        lost

        answers 409 in its place and does not fail the others).'
      operationId: heartbeatLeases
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/HeartbeatBatchCreate'
        required: true
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HeartbeatBatchPublic'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - HTTPBearer: []
  /api/v1/leases/{lease_id}/result:
    put:
      tags:
      - workers
      summary: Upload Result
      operationId: uploadResult
      security:
      - HTTPBearer: []
      parameters:
      - name: lease_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Lease Id
      - name: x-content-sha256
        in: header
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: X-Content-Sha256
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ResultPublic'
        '200':
          description: this exact result is already recorded
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ResultPublic'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such thing
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: 'the worker no longer holds the lease: the result is refused'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the result is refused (check names the rule; the job is queued again), or the request
            does not match the schema
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: 'the store is full or read-only: nothing was stored, retry later (Retry-After)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait before trying again
              schema:
                type: integer
      requestBody:
        required: true
        description: the result EXR (docs/job-format.md)
        content:
          application/octet-stream:
            schema:
              type: string
              format: binary
  /api/v1/leases/{lease_id}/failure:
    post:
      tags:
      - workers
      summary: Report Failure
      operationId: reportFailure
      security:
      - HTTPBearer: []
      parameters:
      - name: lease_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Lease Id
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/FailureCreate'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/FailurePublic'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such thing
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: 'conflict: the worker no longer holds the lease, or the bake is not in a state
            for it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/workers/{worker_id}/sign-off:
    post:
      tags:
      - workers
      summary: Sign Off
      operationId: signOff
      security:
      - HTTPBearer: []
      parameters:
      - name: worker_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Worker Id
      responses:
        '204':
          description: Successful Response
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/bakes:
    post:
      tags:
      - bakes
      summary: Create Bake
      operationId: createBake
      security:
      - HTTPBearer: []
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/BakeCreate'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BakePublic'
        '200':
          description: 'identical inputs were baked or are baking: that bake'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BakePublic'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: not a submit or artist token, or an artist token asking for source commit or a
            priority above the farm's artist priority (field names it)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: bad zone input, or more jobs than max_jobs_per_bake (field names the zone file's
            bake.tile_size), or the request does not match the schema
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: 'the store is full or read-only: nothing was stored, retry later (Retry-After)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait before trying again
              schema:
                type: integer
    get:
      tags:
      - bakes
      summary: List Bakes
      operationId: listBakes
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          default: 200
          title: Limit
      - name: state
        in: query
        required: false
        schema:
          anyOf:
          - type: array
            items:
              type: string
          - type: 'null'
          description: only bakes in these states
          title: State
        description: only bakes in these states
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                type: array
                items:
                  $ref: '#/components/schemas/BakePublic'
                title: Response Listbakes
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/bakes/{bake_id}:
    get:
      tags:
      - bakes
      summary: Get Bake
      operationId: getBake
      parameters:
      - name: bake_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Bake Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BakeDetail'
        '404':
          description: no such thing
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/bakes/{bake_id}/cancel:
    post:
      tags:
      - bakes
      summary: Cancel Bake
      operationId: cancelBake
      security:
      - HTTPBearer: []
      parameters:
      - name: bake_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Bake Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BakePublic'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: not a submit or artist token, or an artist token and a bake its artist did not
            submit
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such thing
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: the bake is already done, failed or cancelled
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/blobs/{sha256}:
    get:
      tags:
      - blobs
      summary: Get Blob
      operationId: getBlob
      security:
      - HTTPBearer: []
      parameters:
      - name: sha256
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{64}$
          description: 64 lower-case hex digits
          title: Sha256
        description: 64 lower-case hex digits
      responses:
        '200':
          description: the blob's bytes (X-Content-SHA256 names them)
          content:
            application/octet-stream:
              schema:
                type: string
                format: binary
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no blob of that sha256
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    put:
      tags:
      - blobs
      summary: Put Blob
      description: 'The body is streamed to a temporary file in the store while it is hashed, and moved

        into place only when its hash is ``sha256``: memory stays flat whatever the size.'
      operationId: putBlob
      security:
      - HTTPBearer: []
      parameters:
      - name: sha256
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{64}$
          description: 64 lower-case hex digits
          title: Sha256
        description: 64 lower-case hex digits
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BlobPublic'
        '200':
          description: already stored
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BlobPublic'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: larger than max_blob_bytes
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the body does not hash to sha256, or the request does not match the schema
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: 'the store is full or read-only: nothing was stored, retry later (Retry-After)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait before trying again
              schema:
                type: integer
      requestBody:
        required: true
        content:
          application/octet-stream:
            schema:
              type: string
              format: binary
  /api/v1/blobs/missing:
    post:
      tags:
      - blobs
      summary: Missing Blobs
      operationId: missingBlobs
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/BlobQuery'
        required: true
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/BlobMissing'
        '400':
          description: the body cannot be parsed as its content type says (not JSON)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: credentials of the wrong kind, or another worker's lease or session
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - HTTPBearer: []
  /api/v1/health:
    get:
      tags:
      - health
      summary: Health
      operationId: health
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '503':
          description: the database or the store is unavailable (field names which; Retry-After)
          headers:
            Retry-After:
              description: seconds to wait before trying again
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /metrics:
    get:
      tags:
      - metrics
      summary: Metrics
      operationId: metrics
      responses:
        '200':
          description: Prometheus text format
          content:
            text/plain:
              schema:
                type: string
  /api/v1/vcs/webhook:
    post:
      tags:
      - vcs
      summary: Webhook
      operationId: vcsWebhook
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/WebhookPublic'
        '401':
          description: missing or wrong signature / token
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no repository is watched
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: payload too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: verified, but not the provider's JSON
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/vcs/status:
    get:
      tags:
      - vcs
      summary: Status
      description: 'The watcher''s state: last processed commit, bakes in flight, recent check-ins and
        failures.'
      operationId: vcsStatus
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/VcsStatus'
        '404':
          description: no repository is watched
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/events:
    get:
      tags:
      - events
      summary: The farm's event stream (Server-Sent Events)
      description: 'The farm''s transitions as Server-Sent Events, live: one message per committed transition
        (`id: <seq>`, `event: <kind>`, `data: <one JSON object>` with `seq`, `kind`, `ts` and the transition''s
        fields). Kinds: `hello` (first message: the current `seq`), `bake_created`, `leased`, `done`,
        `result_identical`, `requeued`, `released`, `failed`, `bake_assembling`, `bake_done`, `bake_failed`,
        `bake_cancelled`, `bake_waiting`, `assembly_deferred`, `worker_registered`, `worker_signed_off`,
        `worker_blocklisted`, `leases_extended`, `artist_added`, `artist_revoked`. A `: keep-alive` comment
        every 15 s. Messages go out in batches, at most every 0.1 s. A client that falls 1000 messages
        behind is disconnected; reconnect with `Last-Event-ID` to get the missed events that are still
        in the scheduler''s ring of the last 1000. Needs the viewer token, the submit token, an artist
        token or a worker session (not the registration token: 403). Browsers read it with fetch and the
        Authorization header (EventSource cannot set headers), never with a token in the URL.'
      operationId: streamEvents
      responses:
        '200':
          description: an endless text/event-stream
          content:
            text/event-stream:
              schema:
                type: string
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - HTTPBearer: []
  /api/v1/bakes/{bake_id}/texture:
    get:
      tags:
      - viewer
      summary: Bake Texture
      description: 'A done bake''s texture, every level (the zone viewer: docs/dashboard.md).'
      operationId: getBakeTexture
      security:
      - HTTPBearer: []
      parameters:
      - name: bake_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Bake Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/TextureData'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such bake, or it has no assembled texture (not done)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/bakes/{bake_id}/geometry:
    get:
      tags:
      - viewer
      summary: Bake Geometry
      description: 'The zone geometry a bake baked: its mesh files in the blob store (the zone viewer''s
        3D view).'
      operationId: getBakeGeometry
      security:
      - HTTPBearer: []
      parameters:
      - name: bake_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Bake Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ZoneGeometry'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such bake
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/vcs/commits/{sha}:
    get:
      tags:
      - vcs
      summary: Vcs Commit
      description: A commit of the watched repository with its trailers (the dashboard's Commits page).
      operationId: vcsCommit
      security:
      - HTTPBearer: []
      parameters:
      - name: sha
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{40}$
          title: Sha
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CommitInfo'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no repository is watched, or it has no such commit
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/farm/history:
    get:
      tags:
      - farm
      summary: Farm History
      description: 'The farm''s last hour, one sample every 10 s: queue depth, jobs leased, workers online,

        jobs done and failed attempts per interval (docs/dashboard.md).'
      operationId: farmHistory
      security:
      - HTTPBearer: []
      parameters:
      - name: since
        in: query
        required: false
        schema:
          type: number
          description: only samples after this Unix time
          default: 0.0
          title: Since
        description: only samples after this Unix time
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/FarmHistoryPublic'
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/bakes/{bake_id}/levels/{level}/preview:
    get:
      tags:
      - viewer
      summary: Level Preview
      description: 'A picture of one level of a bake from its landed tiles (the bake page: docs/dashboard.md).'
      operationId: getLevelPreview
      security:
      - HTTPBearer: []
      parameters:
      - name: bake_id
        in: path
        required: true
        schema:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Bake Id
      - name: level
        in: path
        required: true
        schema:
          type: integer
          maximum: 30
          minimum: 0
          title: Level
      responses:
        '200':
          description: 'the level as far as its jobs have landed (PNG, RGBA: not landed transparent);
            X-Bakefarm-Jobs-Landed: landed/jobs of the level'
          content:
            image/png:
              schema:
                type: string
                format: binary
        '401':
          description: 'missing or unknown credentials (WWW-Authenticate: Bearer)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: the workers' registration token (it only registers)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: no such bake, or no jobs at that level
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: the request does not match the schema (errors lists every reason; field names the
            first), or its content is refused (detail says why)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
components:
  schemas:
    AoJob:
      properties:
        schema:
          type: string
          const: bakefarm.job/1
          title: Schema
        job_id:
          type: string
          maxLength: 300
          minLength: 1
          title: Job Id
          examples:
          - plaza-noon-irradiance-L0-T0_0
        zone:
          $ref: '#/components/schemas/JobZone'
        lighting:
          $ref: '#/components/schemas/JobLighting'
          description: the irradiance product's only
        product:
          type: string
          const: ao
          title: Product
        level:
          type: integer
          minimum: 0.0
          title: Level
          examples:
          - 0
        tile:
          $ref: '#/components/schemas/JobTile'
          description: a rectangle of the level, whose size is resolution >> level
        samples:
          type: integer
          maximum: 1048576.0
          minimum: 1.0
          title: Samples
          examples:
          - 4
        seed:
          type: integer
          minimum: 0.0
          title: Seed
          examples:
          - 1
        settings:
          $ref: '#/components/schemas/JobSettings'
      additionalProperties: false
      type: object
      required:
      - schema
      - job_id
      - zone
      - product
      - level
      - tile
      - samples
      - seed
      - settings
      title: AoJob
    AttemptOutcome:
      type: string
      enum:
      - done
      - failed
      - bad_input
      - rejected
      - expired
      - released
      - cancelled
      title: AttemptOutcome
      description: How one lease of a job ended (``attempts.outcome``; NULL while it runs).
    AttemptPublic:
      properties:
        lease_id:
          type: string
          title: Lease Id
        job_id:
          type: string
          title: Job Id
        worker_id:
          type: string
          title: Worker Id
        started_at:
          type: string
          title: Started At
        ended_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Ended At
        outcome:
          anyOf:
          - $ref: '#/components/schemas/AttemptOutcome'
          - type: 'null'
        message:
          type: string
          title: Message
      type: object
      required:
      - lease_id
      - job_id
      - worker_id
      - started_at
      - ended_at
      - outcome
      - message
      title: AttemptPublic
    BakeCreate:
      properties:
        zone:
          type: string
          pattern: ^[a-z0-9][a-z0-9_-]{0,63}$
          title: Zone
        tod:
          anyOf:
          - type: string
            pattern: ^[a-z0-9][a-z0-9_-]{0,63}$
          - type: 'null'
          title: Tod
          description: time of day; required for irradiance, ignored otherwise
        product:
          type: string
          enum:
          - irradiance
          - ao
          - height
          title: Product
        quality:
          type: string
          enum:
          - preview
          - final
          title: Quality
          default: preview
        samples:
          anyOf:
          - type: integer
            maximum: 1048576.0
            minimum: 1.0
          - type: 'null'
          title: Samples
          description: override the quality's samples
        source:
          type: string
          enum:
          - commit
          - artist
          title: Source
          default: artist
        source_ref:
          type: string
          maxLength: 200
          title: Source Ref
          description: commit id, or who submitted
          default: ''
        priority:
          anyOf:
          - type: integer
            maximum: 1000000.0
            minimum: 1.0
          - type: 'null'
          title: Priority
          description: 'fair-share weight (default: artist 10, commit 1)'
        files:
          items:
            $ref: '#/components/schemas/InputFile'
          type: array
          maxItems: 10000
          minItems: 1
          title: Files
        force:
          type: boolean
          title: Force
          description: bake again even if identical inputs were baked
          default: false
        region:
          anyOf:
          - items:
              type: number
            type: array
            maxItems: 4
            minItems: 4
          - type: 'null'
          title: Region
          description: 'x0, z0, x1, z1 in world metres (x0 < x1, z0 < z1): bake only the tiles a lookup
            in this rectangle can touch and composite them onto base_commit''s checked-in texture; null:
            the whole zone'
        base_commit:
          anyOf:
          - type: string
            pattern: ^[0-9a-f]{40}$
          - type: 'null'
          title: Base Commit
          description: the commit whose checked-in bake a region bake composites onto (40 lowercase hex;
            required with region)
      additionalProperties: false
      type: object
      required:
      - zone
      - product
      - files
      title: BakeCreate
    BakeDetail:
      properties:
        bake_id:
          type: string
          title: Bake Id
        zone:
          type: string
          title: Zone
        tod:
          anyOf:
          - type: string
          - type: 'null'
          title: Tod
        product:
          type: string
          enum:
          - irradiance
          - ao
          - height
          title: Product
        quality:
          type: string
          title: Quality
        samples:
          anyOf:
          - type: integer
          - type: 'null'
          title: Samples
        source:
          type: string
          enum:
          - commit
          - artist
          title: Source
        source_ref:
          type: string
          title: Source Ref
        priority:
          type: integer
          title: Priority
        state:
          $ref: '#/components/schemas/BakeState'
        jobs:
          type: integer
          title: Jobs
        progress:
          $ref: '#/components/schemas/Progress'
        created_at:
          type: string
          title: Created At
        started_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Finished At
        message:
          type: string
          title: Message
        deduplicated:
          type: boolean
          title: Deduplicated
          default: false
        result_dir:
          anyOf:
          - type: string
          - type: 'null'
          title: Result Dir
        submitted_by:
          anyOf:
          - type: string
          - type: 'null'
          title: Submitted By
          description: the artist token's name; null for commit bakes and bakes of the shared submit token
        region:
          anyOf:
          - items:
              type: number
            type: array
          - type: 'null'
          title: Region
          description: 'x0, z0, x1, z1 (m) of a region bake; null: whole zone'
        base_commit:
          anyOf:
          - type: string
          - type: 'null'
          title: Base Commit
          description: the commit a region bake composites onto
        jobs_detail:
          items:
            $ref: '#/components/schemas/JobPublic'
          type: array
          title: Jobs Detail
        attempts:
          items:
            $ref: '#/components/schemas/AttemptPublic'
          type: array
          title: Attempts
        outputs:
          items:
            $ref: '#/components/schemas/Output'
          type: array
          title: Outputs
      type: object
      required:
      - bake_id
      - zone
      - tod
      - product
      - quality
      - samples
      - source
      - source_ref
      - priority
      - state
      - jobs
      - progress
      - created_at
      - started_at
      - finished_at
      - message
      - jobs_detail
      - attempts
      - outputs
      title: BakeDetail
    BakePublic:
      properties:
        bake_id:
          type: string
          title: Bake Id
        zone:
          type: string
          title: Zone
        tod:
          anyOf:
          - type: string
          - type: 'null'
          title: Tod
        product:
          type: string
          enum:
          - irradiance
          - ao
          - height
          title: Product
        quality:
          type: string
          title: Quality
        samples:
          anyOf:
          - type: integer
          - type: 'null'
          title: Samples
        source:
          type: string
          enum:
          - commit
          - artist
          title: Source
        source_ref:
          type: string
          title: Source Ref
        priority:
          type: integer
          title: Priority
        state:
          $ref: '#/components/schemas/BakeState'
        jobs:
          type: integer
          title: Jobs
        progress:
          $ref: '#/components/schemas/Progress'
        created_at:
          type: string
          title: Created At
        started_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
          - type: 'null'
          title: Finished At
        message:
          type: string
          title: Message
        deduplicated:
          type: boolean
          title: Deduplicated
          default: false
        result_dir:
          anyOf:
          - type: string
          - type: 'null'
          title: Result Dir
        submitted_by:
          anyOf:
          - type: string
          - type: 'null'
          title: Submitted By
          description: the artist token's name; null for commit bakes and bakes of the shared submit token
        region:
          anyOf:
          - items:
              type: number
            type: array
          - type: 'null'
          title: Region
          description: 'x0, z0, x1, z1 (m) of a region bake; null: whole zone'
        base_commit:
          anyOf:
          - type: string
          - type: 'null'
          title: Base Commit
          description: the commit a region bake composites onto
      type: object
      required:
      - bake_id
      - zone
      - tod
      - product
      - quality
      - samples
      - source
      - source_ref
      - priority
      - state
      - jobs
      - progress
      - created_at
      - started_at
      - finished_at
      - message
      title: BakePublic
    BakeState:
      type: string
      enum:
      - queued
      - running
      - assembling
      - done
      - failed
      - cancelled
      title: BakeState
      description: 'One bake: (zone, time of day, product, source), owning its jobs.'
    BlobMissing:
      properties:
        missing:
          items:
            type: string
            pattern: ^[0-9a-f]{64}$
          type: array
          title: Missing
      type: object
      required:
      - missing
      title: BlobMissing
    BlobPublic:
      properties:
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
        size:
          type: integer
          title: Size
      type: object
      required:
      - sha256
      - size
      title: BlobPublic
    BlobQuery:
      properties:
        sha256:
          items:
            type: string
            pattern: ^[0-9a-f]{64}$
          type: array
          maxItems: 100000
          title: Sha256
      additionalProperties: false
      type: object
      required:
      - sha256
      title: BlobQuery
    Bounds:
      properties:
        x0:
          type: number
          title: X0
        z0:
          type: number
          title: Z0
        x1:
          type: number
          title: X1
        z1:
          type: number
          title: Z1
      additionalProperties: false
      type: object
      required:
      - x0
      - z0
      - x1
      - z1
      title: Bounds
    CommitInfo:
      properties:
        commit:
          type: string
          title: Commit
        summary:
          type: string
          title: Summary
          description: the first line of the message
        author:
          type: string
          title: Author
        committed_at:
          type: string
          title: Committed At
        parents:
          items:
            type: string
          type: array
          title: Parents
        trailers:
          items:
            $ref: '#/components/schemas/Trailer'
          type: array
          title: Trailers
          description: the message's trailer block, in order
      additionalProperties: false
      type: object
      required:
      - commit
      - summary
      - author
      - committed_at
      - parents
      - trailers
      title: CommitInfo
    FailureCreate:
      properties:
        message:
          type: string
          maxLength: 20000
          title: Message
        bad_input:
          type: boolean
          title: Bad Input
          description: 'the job''s inputs are bad: it fails at once, not retried'
          default: false
      additionalProperties: false
      type: object
      required:
      - message
      title: FailureCreate
    FailurePublic:
      properties:
        state:
          $ref: '#/components/schemas/JobState'
      type: object
      required:
      - state
      title: FailurePublic
    FarmHistoryPublic:
      properties:
        interval_s:
          type: number
          title: Interval S
          description: seconds between samples
        started_at:
          type: number
          title: Started At
          description: 'when this scheduler started (Unix seconds): queue depth, workers and failures
            before it are null (the jobs done are read from the attempts)'
        t:
          items:
            type: number
          type: array
          title: T
          description: each sample's time (Unix seconds), oldest first, the last hour
        queued:
          items:
            anyOf:
            - type: integer
            - type: 'null'
          type: array
          title: Queued
          description: jobs waiting for a worker
        leased:
          items:
            anyOf:
            - type: integer
            - type: 'null'
          type: array
          title: Leased
          description: jobs leased to a worker
        workers_online:
          items:
            anyOf:
            - type: integer
            - type: 'null'
          type: array
          title: Workers Online
          description: workers seen within a lease
        done:
          items:
            type: integer
          type: array
          title: Done
          description: jobs that finished in the interval ending at t
        failed:
          items:
            anyOf:
            - type: integer
            - type: 'null'
          type: array
          title: Failed
          description: attempts that failed in the interval ending at t (retried or failed for good)
      additionalProperties: false
      type: object
      required:
      - interval_s
      - started_at
      - t
      - queued
      - leased
      - workers_online
      - done
      - failed
      title: FarmHistoryPublic
    FieldError:
      description: One reason a request did not match the schema (pydantic's error, location first).
      properties:
        loc:
          description: 'where: body, query, path or header, then the field path'
          items:
            anyOf:
            - type: string
            - type: integer
          title: Loc
          type: array
        msg:
          title: Msg
          type: string
        type:
          description: pydantic's error type, e.g. missing, string_too_long
          title: Type
          type: string
      required:
      - loc
      - msg
      - type
      title: FieldError
      type: object
    FileRef:
      properties:
        name:
          type: string
          maxLength: 255
          minLength: 1
          title: Name
          description: a plain file name, unique among the zone's files (laid out in one folder)
          examples:
          - city.bin
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
          examples:
          - '0000000000000000000000000000000000000000000000000000000000000000'
      additionalProperties: false
      type: object
      required:
      - name
      - sha256
      title: FileRef
    GeometryFile:
      properties:
        path:
          type: string
          title: Path
          description: relative to the zone's folder, as the bake's inputs name it
        sha256:
          type: string
          title: Sha256
          description: 'the file in the blob store: GET /api/v1/blobs/{sha256}'
      additionalProperties: false
      type: object
      required:
      - path
      - sha256
      title: GeometryFile
    GeometryRef:
      properties:
        name:
          type: string
          maxLength: 255
          minLength: 1
          title: Name
          description: a plain file name, unique among the zone's files (laid out in one folder)
          examples:
          - city.gltf
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
          examples:
          - '2222222222222222222222222222222222222222222222222222222222222222'
        resources:
          items:
            $ref: '#/components/schemas/FileRef'
          type: array
          title: Resources
          description: files the geometry references (glTF buffers and images, OBJ material libraries),
            relative to it
      additionalProperties: false
      type: object
      required:
      - name
      - sha256
      title: GeometryRef
    Health:
      properties:
        status:
          type: string
          const: ok
          title: Status
        version:
          type: string
          title: Version
        database:
          type: string
          title: Database
        store:
          type: string
          title: Store
        schema_revision:
          type: string
          title: Schema Revision
      type: object
      required:
      - status
      - version
      - database
      - store
      - schema_revision
      title: Health
    HeartbeatBatchCreate:
      properties:
        leases:
          items:
            $ref: '#/components/schemas/LeaseBeat'
          type: array
          maxItems: 32
          minItems: 1
          title: Leases
          description: the leases to extend (1..32)
      additionalProperties: false
      type: object
      required:
      - leases
      title: HeartbeatBatchCreate
    HeartbeatBatchPublic:
      properties:
        leases:
          items:
            $ref: '#/components/schemas/LeaseBeatPublic'
          type: array
          title: Leases
          description: one answer per lease asked, in the same order
      type: object
      required:
      - leases
      title: HeartbeatBatchPublic
    HeartbeatCreate:
      properties:
        done:
          type: integer
          maximum: 2147483647.0
          minimum: 0.0
          title: Done
        total:
          type: integer
          maximum: 2147483647.0
          minimum: 0.0
          title: Total
      additionalProperties: false
      type: object
      required:
      - done
      - total
      title: HeartbeatCreate
    HeartbeatPublic:
      properties:
        action:
          type: string
          enum:
          - continue
          - abort
          title: Action
        lease_expiry:
          anyOf:
          - type: string
          - type: 'null'
          title: Lease Expiry
      type: object
      required:
      - action
      title: HeartbeatPublic
    HeightJob:
      properties:
        schema:
          type: string
          const: bakefarm.job/1
          title: Schema
        job_id:
          type: string
          maxLength: 300
          minLength: 1
          title: Job Id
          examples:
          - plaza-noon-irradiance-L0-T0_0
        zone:
          $ref: '#/components/schemas/JobZone'
        lighting:
          $ref: '#/components/schemas/JobLighting'
          description: the irradiance product's only
        product:
          type: string
          const: height
          title: Product
        level:
          type: integer
          const: 0
          title: Level
          description: height jobs are level 0
        tile:
          $ref: '#/components/schemas/JobTile'
          description: a rectangle of the level, whose size is resolution >> level
        samples:
          type: integer
          maximum: 1048576.0
          minimum: 1.0
          title: Samples
          examples:
          - 4
        seed:
          type: integer
          minimum: 0.0
          title: Seed
          examples:
          - 1
        settings:
          $ref: '#/components/schemas/JobSettings'
      additionalProperties: false
      type: object
      required:
      - schema
      - job_id
      - zone
      - product
      - level
      - tile
      - samples
      - seed
      - settings
      title: HeightJob
    InputFile:
      properties:
        path:
          type: string
          maxLength: 1000
          minLength: 1
          title: Path
          description: relative POSIX path inside the zone folder (no '..', no absolute paths)
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
      additionalProperties: false
      type: object
      required:
      - path
      - sha256
      title: InputFile
    IrradianceJob:
      properties:
        schema:
          type: string
          const: bakefarm.job/1
          title: Schema
        job_id:
          type: string
          maxLength: 300
          minLength: 1
          title: Job Id
          examples:
          - plaza-noon-irradiance-L0-T0_0
        zone:
          $ref: '#/components/schemas/JobZone'
        lighting:
          $ref: '#/components/schemas/JobLighting'
        product:
          type: string
          const: irradiance
          title: Product
        level:
          type: integer
          minimum: 0.0
          title: Level
          examples:
          - 0
        tile:
          $ref: '#/components/schemas/JobTile'
          description: a rectangle of the level, whose size is resolution >> level
        samples:
          type: integer
          maximum: 1048576.0
          minimum: 1.0
          title: Samples
          examples:
          - 4
        seed:
          type: integer
          minimum: 0.0
          title: Seed
          examples:
          - 1
        settings:
          $ref: '#/components/schemas/JobSettings'
      additionalProperties: false
      type: object
      required:
      - schema
      - job_id
      - zone
      - lighting
      - product
      - level
      - tile
      - samples
      - seed
      - settings
      title: IrradianceJob
      description: 'An irradiance job: it needs the lighting.'
    JobLighting:
      properties:
        sun:
          $ref: '#/components/schemas/Sun'
        sky:
          oneOf:
          - $ref: '#/components/schemas/SkyConstant'
          - $ref: '#/components/schemas/SkyGradient'
          - $ref: '#/components/schemas/SkyEnvmap'
          title: Sky
          discriminator:
            propertyName: type
            mapping:
              constant: '#/components/schemas/SkyConstant'
              envmap: '#/components/schemas/SkyEnvmap'
              gradient: '#/components/schemas/SkyGradient'
        point_lights:
          items:
            $ref: '#/components/schemas/PointLight'
          type: array
          title: Point Lights
        spot_lights:
          items:
            $ref: '#/components/schemas/SpotLight'
          type: array
          title: Spot Lights
      additionalProperties: false
      type: object
      required:
      - sky
      - point_lights
      - spot_lights
      title: JobLighting
    JobPublic:
      properties:
        job_id:
          type: string
          title: Job Id
        product:
          type: string
          enum:
          - irradiance
          - ao
          - height
          title: Product
        level:
          type: integer
          title: Level
        width:
          type: integer
          title: Width
        height:
          type: integer
          title: Height
        state:
          $ref: '#/components/schemas/JobState'
        leases:
          type: integer
          title: Leases
        failures:
          type: integer
          title: Failures
        worker_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Worker Id
        done:
          type: integer
          title: Done
        total:
          type: integer
          title: Total
        result_sha256:
          anyOf:
          - type: string
          - type: 'null'
          title: Result Sha256
        seconds:
          anyOf:
          - type: number
          - type: 'null'
          title: Seconds
        message:
          type: string
          title: Message
      type: object
      required:
      - job_id
      - product
      - level
      - width
      - height
      - state
      - leases
      - failures
      - worker_id
      - done
      - total
      - result_sha256
      - seconds
      - message
      title: JobPublic
    JobSettings:
      properties:
        max_bounces:
          type: integer
          maximum: 1024.0
          minimum: 1.0
          title: Max Bounces
          examples:
          - 4
        include_direct:
          type: boolean
          title: Include Direct
          examples:
          - false
        ao_radius:
          type: number
          exclusiveMinimum: 0.0
          title: Ao Radius
          examples:
          - 5.0
        estimator:
          type: string
          enum:
          - path
          - cache
          - guided
          title: Estimator
          description: default path
        target_rel_error:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Target Rel Error
          description: 'default 0: no adaptive sampling'
          examples:
          - 0.05
        min_samples:
          type: integer
          maximum: 1048576.0
          minimum: 1.0
          title: Min Samples
          description: 'adaptive: the first check'
          examples:
          - 2
        check_steps:
          type: integer
          maximum: 8.0
          minimum: 1.0
          title: Check Steps
          description: 'default 1: adaptive: convergence checks per doubling of the samples (2: 512, 768,
            1024, 1536)'
          examples:
          - 1
        error_batches:
          type: integer
          maximum: 64.0
          minimum: 1.0
          title: Error Batches
          description: 'default 8: independently scrambled batches whose spread is the stated error (1:
            sqrt(var / n))'
          examples:
          - 8
        validity:
          type: string
          enum:
          - paired
          - two_sided
          - w_only
          title: Validity
          description: 'default paired: the sample rule'
        max_backface_fraction:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Max Backface Fraction
          description: 'default 1 (off): a texel whose sample directions first meet a back face in more
            than this share is inside'
          examples:
          - 1.0
        min_valid_fraction:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Min Valid Fraction
          description: 'default 0.05: adaptive: a texel confidently below this valid fraction is declared
            invalid'
          examples:
          - 0.05
        area_average:
          type: boolean
          title: Area Average
          description: default true
          examples:
          - true
        skip_emissive:
          type: boolean
          title: Skip Emissive
          description: default false
          examples:
          - false
        sample_emitters:
          type: boolean
          title: Sample Emitters
          description: 'default true: next-event estimation of emissive triangles and envmap skies'
          examples:
          - true
        lights_by_contribution:
          type: boolean
          title: Lights By Contribution
          description: 'default false: a path vertex picks its local light by its contribution there,
            not by power'
          examples:
          - false
        light_connections:
          type: boolean
          title: Light Connections
          description: 'default false: each sample also connects p to where light from a local light or
            an emitter first lands (MIS)'
          examples:
          - false
        connected_vertices:
          type: integer
          maximum: 4.0
          minimum: 0.0
          title: Connected Vertices
          description: 'default 0: with light_connections, where that light lands is also connected to
            the path''s first N hits (MIS)'
          examples:
          - 0
        emitters_by_contribution:
          type: boolean
          title: Emitters By Contribution
          description: 'default false: a path vertex picks an emissive triangle by its cluster''s power
            over distance squared'
          examples:
          - false
        sampler:
          type: string
          enum:
          - sobol
          - random
          title: Sampler
          description: default sobol
        cache_cell:
          type: number
          minimum: 0.0
          title: Cache Cell
          description: metres; default the level-0 texel size
          examples:
          - 0.5
        cache_angle:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Cache Angle
          description: default 0.1
          examples:
          - 0.1
        cache_samples:
          type: integer
          maximum: 65536.0
          minimum: 1.0
          title: Cache Samples
          description: default 16
          examples:
          - 4
      additionalProperties: false
      type: object
      required:
      - max_bounces
      - include_direct
      - ao_radius
      title: JobSettings
      description: 'The bake settings; the keys after ``ao_radius`` are the estimator''s (docs/job-format.md):

        absent, the job bakes with the plain path tracer.'
    JobState:
      type: string
      enum:
      - queued
      - leased
      - done
      - failed
      - cancelled
      title: JobState
      description: One slice job (a tile of one product at one level).
    JobTile:
      properties:
        x:
          type: integer
          minimum: 0.0
          title: X
          examples:
          - 0
        y:
          type: integer
          minimum: 0.0
          title: Y
          examples:
          - 0
        width:
          type: integer
          minimum: 1.0
          title: Width
          examples:
          - 8
        height:
          type: integer
          minimum: 1.0
          title: Height
          examples:
          - 8
      additionalProperties: false
      type: object
      required:
      - x
      - y
      - width
      - height
      title: JobTile
    JobZone:
      properties:
        name:
          type: string
          minLength: 1
          title: Name
          examples:
          - plaza
        bounds:
          $ref: '#/components/schemas/ZoneBounds'
          description: metres, world x/z (y up)
        resolution:
          type: integer
          maximum: 16384.0
          minimum: 1.0
          title: Resolution
          description: texels a side at level 0 (a power of two)
          examples:
          - 16
        levels:
          items:
            type: number
          type: array
          minItems: 1
          title: Levels
          description: heights of the levels, strictly increasing; at most log2(resolution) + 1 of them
          examples:
          - - 1.0
            - 3.0
        geometry:
          items:
            $ref: '#/components/schemas/GeometryRef'
          type: array
          title: Geometry
      additionalProperties: false
      type: object
      required:
      - name
      - bounds
      - resolution
      - levels
      - geometry
      title: JobZone
    LeaseBeat:
      properties:
        lease_id:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: Lease Id
        done:
          type: integer
          maximum: 2147483647.0
          minimum: 0.0
          title: Done
        total:
          type: integer
          maximum: 2147483647.0
          minimum: 0.0
          title: Total
      additionalProperties: false
      type: object
      required:
      - lease_id
      - done
      - total
      title: LeaseBeat
    LeaseBeatPublic:
      properties:
        lease_id:
          type: string
          title: Lease Id
        status:
          type: integer
          enum:
          - 200
          - 403
          - 404
          - 409
          title: Status
        action:
          anyOf:
          - type: string
            enum:
            - continue
            - abort
          - type: 'null'
          title: Action
        lease_expiry:
          anyOf:
          - type: string
          - type: 'null'
          title: Lease Expiry
        detail:
          anyOf:
          - type: string
          - type: 'null'
          title: Detail
      type: object
      required:
      - lease_id
      - status
      title: LeaseBeatPublic
      description: 'One lease''s answer: status 200 with its action, or the status the single heartbeat
        would

        answer for it (403 another worker''s, 404 unknown, 409 no longer held: drop that job).'
    LeasePublic:
      properties:
        lease_id:
          type: string
          title: Lease Id
        lease_expiry:
          type: string
          title: Lease Expiry
          description: ISO 8601 UTC
        job:
          oneOf:
          - $ref: '#/components/schemas/IrradianceJob'
          - $ref: '#/components/schemas/AoJob'
          - $ref: '#/components/schemas/HeightJob'
          title: Job
          discriminator:
            propertyName: product
            mapping:
              ao: '#/components/schemas/AoJob'
              height: '#/components/schemas/HeightJob'
              irradiance: '#/components/schemas/IrradianceJob'
        more:
          items:
            $ref: '#/components/schemas/LeasedJob'
          type: array
          title: More
          description: 'leaseJob with max_jobs > 1: the batch''s other jobs (possibly none), each with
            its own lease; absent when max_jobs is 1'
      type: object
      required:
      - lease_id
      - lease_expiry
      - job
      title: LeasePublic
    LeasedJob:
      properties:
        lease_id:
          type: string
          title: Lease Id
        lease_expiry:
          type: string
          title: Lease Expiry
          description: ISO 8601 UTC
        job:
          oneOf:
          - $ref: '#/components/schemas/IrradianceJob'
          - $ref: '#/components/schemas/AoJob'
          - $ref: '#/components/schemas/HeightJob'
          title: Job
          discriminator:
            propertyName: product
            mapping:
              ao: '#/components/schemas/AoJob'
              height: '#/components/schemas/HeightJob'
              irradiance: '#/components/schemas/IrradianceJob'
      type: object
      required:
      - lease_id
      - lease_expiry
      - job
      title: LeasedJob
      description: One job of a batch lease, with its own lease (heartbeated, uploaded, lost on its own).
    Output:
      properties:
        path:
          type: string
          title: Path
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
        size:
          type: integer
          title: Size
      type: object
      required:
      - path
      - sha256
      - size
      title: Output
    PointLight:
      properties:
        position:
          items:
            type: number
          type: array
          maxItems: 3
          minItems: 3
          title: Position
          examples:
          - - 0.0
            - 2.0
            - 0.0
        intensity:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Intensity
          description: RGB W/sr
          examples:
          - - 10.0
            - 10.0
            - 10.0
      additionalProperties: false
      type: object
      required:
      - position
      - intensity
      title: PointLight
    Problem:
      description: 'Every error answer of the farm: an RFC 9457 problem (content type

        ``application/problem+json``).  ``detail`` is always one human-readable string; ``field``

        names the input at fault when there is one.'
      properties:
        type:
          default: about:blank
          description: 'RFC 9457: about:blank, the status code says it all'
          title: Type
          type: string
        title:
          description: the status code's phrase, e.g. Conflict
          title: Title
          type: string
        status:
          maximum: 599
          minimum: 400
          title: Status
          type: integer
        detail:
          description: what went wrong, for a person
          title: Detail
          type: string
        field:
          anyOf:
          - type: string
          - type: 'null'
          default: null
          description: the request field (or file) at fault, dotted
          title: Field
        check:
          anyOf:
          - type: string
          - type: 'null'
          default: null
          description: 'uploadResult 422: the rule the result failed (docs/job-format.md)'
          title: Check
        errors:
          anyOf:
          - items:
              $ref: '#/components/schemas/FieldError'
            type: array
          - type: 'null'
          default: null
          description: '422 for a request the schema refuses: every reason'
          title: Errors
      required:
      - title
      - status
      - detail
      title: Problem
      type: object
    Progress:
      properties:
        queued:
          type: integer
          title: Queued
          default: 0
        leased:
          type: integer
          title: Leased
          default: 0
        done:
          type: integer
          title: Done
          default: 0
        failed:
          type: integer
          title: Failed
          default: 0
        cancelled:
          type: integer
          title: Cancelled
          default: 0
        fraction:
          type: number
          title: Fraction
          default: 0.0
      type: object
      title: Progress
    ResultPublic:
      properties:
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
      type: object
      required:
      - sha256
      title: ResultPublic
    SkyConstant:
      properties:
        type:
          type: string
          const: constant
          title: Type
        radiance:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Radiance
          description: RGB, not negative
          examples:
          - - 0.4
            - 0.5
            - 0.6
      additionalProperties: false
      type: object
      required:
      - type
      - radiance
      title: SkyConstant
    SkyEnvmap:
      properties:
        type:
          type: string
          const: envmap
          title: Type
        name:
          type: string
          maxLength: 255
          minLength: 1
          title: Name
          description: the sky map's file name
          examples:
          - sky.exr
        sha256:
          type: string
          pattern: ^[0-9a-f]{64}$
          title: Sha256
          examples:
          - '1111111111111111111111111111111111111111111111111111111111111111'
        scale:
          type: number
          minimum: 0.0
          title: Scale
          examples:
          - 1.0
        rotation:
          type: number
          title: Rotation
          description: radians about +y
          examples:
          - 0.0
      additionalProperties: false
      type: object
      required:
      - type
      - name
      - sha256
      - scale
      - rotation
      title: SkyEnvmap
    SkyGradient:
      properties:
        type:
          type: string
          const: gradient
          title: Type
        zenith:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Zenith
          description: RGB, not negative
          examples:
          - - 0.2
            - 0.3
            - 0.6
        horizon:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Horizon
          description: RGB, not negative
          examples:
          - - 0.6
            - 0.7
            - 0.8
        ground:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Ground
          description: RGB, not negative
          examples:
          - - 0.1
            - 0.1
            - 0.1
      additionalProperties: false
      type: object
      required:
      - type
      - zenith
      - horizon
      - ground
      title: SkyGradient
    SpotLight:
      properties:
        position:
          items:
            type: number
          type: array
          maxItems: 3
          minItems: 3
          title: Position
          examples:
          - - 0.0
            - 4.0
            - 0.0
        direction:
          items:
            type: number
          type: array
          maxItems: 3
          minItems: 3
          title: Direction
          description: not zero
          examples:
          - - 0.0
            - -1.0
            - 0.0
        intensity:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Intensity
          description: RGB W/sr
          examples:
          - - 50.0
            - 50.0
            - 50.0
        cos_outer:
          type: number
          maximum: 1.0
          minimum: -1.0
          title: Cos Outer
          examples:
          - 0.76
        cos_inner:
          type: number
          maximum: 1.0
          minimum: -1.0
          title: Cos Inner
          description: cos_outer..1
          examples:
          - 0.86
      additionalProperties: false
      type: object
      required:
      - position
      - direction
      - intensity
      - cos_outer
      - cos_inner
      title: SpotLight
    Sun:
      properties:
        direction:
          items:
            type: number
          type: array
          maxItems: 3
          minItems: 3
          title: Direction
          description: unit vector towards the sun
          examples:
          - - 0.0
            - 0.8
            - -0.6
        irradiance:
          items:
            type: number
            minimum: 0.0
          type: array
          maxItems: 3
          minItems: 3
          title: Irradiance
          description: RGB W/m^2
          examples:
          - - 800.0
            - 780.0
            - 750.0
        angular_radius:
          type: number
          maximum: 0.5
          minimum: 0.0
          title: Angular Radius
          description: radians
          examples:
          - 0.0047
      additionalProperties: false
      type: object
      required:
      - direction
      - irradiance
      - angular_radius
      title: Sun
    TextureData:
      properties:
        bake_id:
          type: string
          title: Bake Id
        zone:
          type: string
          title: Zone
        product:
          type: string
          title: Product
        tod:
          anyOf:
          - type: string
          - type: 'null'
          title: Tod
        channels:
          items:
            type: string
          type: array
          title: Channels
        bounds:
          $ref: '#/components/schemas/Bounds'
        heights:
          items:
            type: number
          type: array
          title: Heights
          description: h_k of level k (m); lod is piecewise linear in y between them
        levels:
          items:
            $ref: '#/components/schemas/TextureLevel'
          type: array
          title: Levels
      additionalProperties: false
      type: object
      required:
      - bake_id
      - zone
      - product
      - tod
      - channels
      - bounds
      - heights
      - levels
      title: TextureData
    TextureLevel:
      properties:
        level:
          type: integer
          title: Level
        size:
          type: integer
          title: Size
          description: texels a side
        data:
          type: string
          title: Data
          description: base64 of size * size * len(channels) float32, little-endian, row-major (row 0
            at z0, column 0 at x0), channels interleaved
      additionalProperties: false
      type: object
      required:
      - level
      - size
      - data
      title: TextureLevel
    Trailer:
      properties:
        key:
          type: string
          title: Key
        value:
          type: string
          title: Value
      additionalProperties: false
      type: object
      required:
      - key
      - value
      title: Trailer
    VcsStatus:
      properties:
        repo:
          type: string
          title: Repo
        branch:
          type: string
          title: Branch
        last_commit:
          anyOf:
          - type: string
          - type: 'null'
          title: Last Commit
        fetches:
          type: integer
          title: Fetches
        products:
          additionalProperties: true
          type: object
          title: Products
        groups:
          additionalProperties: true
          type: object
          title: Groups
        checkins:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Checkins
          description: the last 20
        failures:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Failures
          description: the last 20
        events:
          items:
            additionalProperties: true
            type: object
          type: array
          title: Events
          description: the last 50
      type: object
      required:
      - repo
      - branch
      - last_commit
      - fetches
      - products
      - groups
      - checkins
      - failures
      - events
      title: VcsStatus
      description: 'The watcher''s state (docs/vcs.md): its own records, passed through.'
    WebhookPublic:
      properties:
        triggered:
          type: boolean
          title: Triggered
          description: a fetch of the watched repository was started
        provider:
          type: string
          title: Provider
          description: github, gitea or gitlab
        ignored:
          type: string
          title: Ignored
          description: why a verified delivery triggered nothing
        after:
          anyOf:
          - type: string
          - type: 'null'
          title: After
          description: the pushed commit (triggered deliveries)
      type: object
      required:
      - triggered
      title: WebhookPublic
    WorkerCreate:
      properties:
        name:
          type: string
          maxLength: 200
          minLength: 1
          title: Name
        hostname:
          type: string
          maxLength: 255
          minLength: 1
          title: Hostname
        version:
          type: string
          maxLength: 100
          minLength: 1
          title: Version
        threads:
          type: integer
          maximum: 4096.0
          minimum: 1.0
          title: Threads
      additionalProperties: false
      type: object
      required:
      - name
      - hostname
      - version
      - threads
      title: WorkerCreate
    WorkerPublic:
      properties:
        worker_id:
          type: string
          title: Worker Id
        name:
          type: string
          title: Name
        hostname:
          type: string
          title: Hostname
        version:
          type: string
          title: Version
        threads:
          type: integer
          title: Threads
        registered_at:
          type: string
          title: Registered At
        last_seen:
          type: string
          title: Last Seen
        state:
          $ref: '#/components/schemas/WorkerState'
          description: 'lost: not seen for more than lease_seconds (its lease would have expired)'
        online:
          type: boolean
          title: Online
          description: state is online or busy
        signed_off:
          type: boolean
          title: Signed Off
        job_id:
          anyOf:
          - type: string
          - type: 'null'
          title: Job Id
        blocklisted_bakes:
          items:
            type: string
          type: array
          title: Blocklisted Bakes
          description: 'bakes this worker is kept off: it failed blocklist_after of their jobs (bake ids,
            oldest first)'
        excluded_jobs:
          items:
            type: string
          type: array
          title: Excluded Jobs
          description: jobs still queued or leased that this worker failed or let expire, so never gets
            again (job ids, at most 50)
      type: object
      required:
      - worker_id
      - name
      - hostname
      - version
      - threads
      - registered_at
      - last_seen
      - state
      - online
      - signed_off
      title: WorkerPublic
    WorkerSession:
      properties:
        worker_id:
          type: string
          title: Worker Id
        session_token:
          type: string
          title: Session Token
        heartbeat_interval_s:
          type: number
          title: Heartbeat Interval S
        lease_seconds:
          type: number
          title: Lease Seconds
      type: object
      required:
      - worker_id
      - session_token
      - heartbeat_interval_s
      - lease_seconds
      title: WorkerSession
    WorkerState:
      type: string
      enum:
      - online
      - busy
      - lost
      - signed_off
      title: WorkerState
      description: What the farm says of a worker (derived from ``signed_off``, ``last_seen`` and its
        lease).
    ZoneBounds:
      properties:
        x0:
          type: number
          title: X0
          examples:
          - -8.0
        z0:
          type: number
          title: Z0
          examples:
          - -8.0
        x1:
          type: number
          title: X1
          description: more than x0
          examples:
          - 8.0
        z1:
          type: number
          title: Z1
          description: more than z0
          examples:
          - 8.0
      additionalProperties: false
      type: object
      required:
      - x0
      - z0
      - x1
      - z1
      title: ZoneBounds
    ZoneGeometry:
      properties:
        bake_id:
          type: string
          title: Bake Id
        zone:
          type: string
          title: Zone
        meshes:
          items:
            $ref: '#/components/schemas/GeometryFile'
          type: array
          title: Meshes
          description: the zone's geometry (glTF, GLB or OBJ), as the bake baked it
        files:
          items:
            $ref: '#/components/schemas/GeometryFile'
          type: array
          title: Files
          description: every input of the bake (a glTF's buffers and images resolve against these paths)
      additionalProperties: false
      type: object
      required:
      - bake_id
      - zone
      - meshes
      - files
      title: ZoneGeometry
  securitySchemes:
    HTTPBearer:
      type: http
      description: worker token, worker session token, submit token or an artist token
      scheme: bearer
