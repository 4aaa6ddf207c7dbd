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
      operationId: register_api_v1_workers_register_post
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
        '401':
          description: Unauthorized
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: Forbidden
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      security:
      - HTTPBearer: []
  /api/v1/workers:
    get:
      tags:
      - workers
      summary: List Workers
      operationId: list_workers_api_v1_workers_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/WorkerPublic'
                type: array
                title: Response List Workers Api V1 Workers Get
  /api/v1/workers/{worker_id}/lease:
    post:
      tags:
      - workers
      summary: Lease
      operationId: lease_api_v1_workers__worker_id__lease_post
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
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/LeasePublic'
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '204':
          description: no job came within the wait
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/leases/{lease_id}/heartbeat:
    post:
      tags:
      - workers
      summary: Heartbeat
      operationId: heartbeat_api_v1_leases__lease_id__heartbeat_post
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
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Conflict
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/leases/{lease_id}/result:
    put:
      tags:
      - workers
      summary: Upload Result
      operationId: upload_result_api_v1_leases__lease_id__result_put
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
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '200':
          description: this exact result is already recorded
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ResultPublic'
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Conflict
        '422':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unprocessable Entity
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
      operationId: report_failure_api_v1_leases__lease_id__failure_post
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
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Conflict
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/workers/{worker_id}/sign-off:
    post:
      tags:
      - workers
      summary: Sign Off
      operationId: sign_off_api_v1_workers__worker_id__sign_off_post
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/bakes:
    post:
      tags:
      - bakes
      summary: Create Bake
      operationId: create_bake_api_v1_bakes_post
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
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '422':
          description: bad zone input, or more jobs than max_jobs_per_bake (field names the zone file's
            bake.tile_size)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: 'the store is full or read-only: retry later'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
    get:
      tags:
      - bakes
      summary: List Bakes
      operationId: list_bakes_api_v1_bakes_get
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
                title: Response List Bakes Api V1 Bakes Get
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/bakes/{bake_id}:
    get:
      tags:
      - bakes
      summary: Get Bake
      operationId: get_bake_api_v1_bakes__bake_id__get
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/bakes/{bake_id}/cancel:
    post:
      tags:
      - bakes
      summary: Cancel Bake
      operationId: cancel_bake_api_v1_bakes__bake_id__cancel_post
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '409':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Conflict
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /api/v1/blobs/{sha256}:
    get:
      tags:
      - blobs
      summary: Get Blob
      operationId: get_blob_api_v1_blobs__sha256__get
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
          description: Successful Response
          content:
            application/octet-stream: {}
        '401':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '404':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not Found
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
    put:
      tags:
      - blobs
      summary: Put Blob
      description: 'The body is streamed to a temporary file in the store while it is hashed, and moved

        into place only when its hash is ``sha256``: memory stays flat whatever the size.'
      operationId: put_blob_api_v1_blobs__sha256__put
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unauthorized
        '403':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Forbidden
        '413':
          description: larger than max_blob_bytes
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unprocessable Entity
        '507':
          description: 'the store is full or read-only: retry later (Retry-After)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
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
      operationId: missing_blobs_api_v1_blobs_missing_post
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
        '401':
          description: Unauthorized
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: Forbidden
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
      security:
      - HTTPBearer: []
  /api/v1/health:
    get:
      tags:
      - health
      summary: Health
      operationId: health_api_v1_health_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
        '503':
          description: the database or the store is unavailable (field names which)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Problem'
  /metrics:
    get:
      tags:
      - metrics
      summary: Metrics
      operationId: metrics_metrics_get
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
      operationId: webhook_api_v1_vcs_webhook_post
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
        '401':
          description: missing or wrong signature / token
        '404':
          description: no repository is watched
        '413':
          description: payload too large
        '422':
          description: verified, but not the provider's JSON
  /api/v1/vcs/status:
    get:
      tags:
      - vcs
      summary: Status
      description: 'The watcher''s state: last processed commit, bakes in flight, recent check-ins and
        failures.'
      operationId: status_api_v1_vcs_status_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
components:
  schemas:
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
    HTTPValidationError:
      properties:
        detail:
          items:
            $ref: '#/components/schemas/ValidationError'
          type: array
          title: Detail
      type: object
      title: HTTPValidationError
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
          additionalProperties: true
          type: object
          title: Job
          description: the job document (docs/job-format.md, inputs by sha256)
      type: object
      required:
      - lease_id
      - lease_expiry
      - job
      title: LeasePublic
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
    Problem:
      properties:
        detail:
          type: string
          title: Detail
        field:
          anyOf:
          - type: string
          - type: 'null'
          title: Field
      type: object
      required:
      - detail
      title: Problem
      description: 'Every error the farm raises itself: what went wrong and which field.'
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
    ValidationError:
      properties:
        loc:
          items:
            anyOf:
            - type: string
            - type: integer
          type: array
          title: Location
        msg:
          type: string
          title: Message
        type:
          type: string
          title: Error Type
        input:
          title: Input
        ctx:
          type: object
          title: Context
      type: object
      required:
      - loc
      - msg
      - type
      title: ValidationError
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
  securitySchemes:
    HTTPBearer:
      type: http
      description: worker token, worker session token or submit token
      scheme: bearer
